//! The rendered scene (SIMULATED): the room (an axis-aligned box seen from inside: the hangar,
//! or outdoors the ground, the tree line and the sky), the solids standing in it (racing gates,
//! outdoor structures: boxes turned about the vertical) and their textures ([`super::texture`]).
//!
//! Owns the geometry and which texture each surface has; where things stand is
//! [`super::layout`]'s, how a ray meets them is [`super::frame`]'s.
//!
//! Surface coordinates `(u, v)` \[m\]: on a room face from the room's low corner along
//! [`Face::tangent_axes`]; on a solid's face from the solid's low corner along the same axes in
//! the solid's own frame (x along its yaw, z up), plus an offset per solid and face, wrapped
//! into its texture's extent (solids of a kind share one texture).

use super::RenderConfig;
use super::texture::{FaceTexture, SurfaceLook, TextureStream};
use crate::error::{DataError, Result};
use crate::sim::racing::Environment;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// One face of the room. Its 2-D coordinates `(u, v)` are metres from the room's low corner
/// along two world axes ([`Face::tangent_axes`]): `x` walls `(y, z)`, `y` walls `(x, z)`, floor
/// and ceiling `(x, y)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Face {
    /// The wall at `x = lo.x`.
    XMin,
    /// The wall at `x = hi.x`.
    XMax,
    YMin,
    YMax,
    /// `z = lo.z`.
    Floor,
    /// `z = hi.z`.
    Ceiling,
}

impl Face {
    /// The six faces in index order (`2 × normal axis + (1 on the high side)`).
    pub const ALL: [Face; 6] = [
        Face::XMin,
        Face::XMax,
        Face::YMin,
        Face::YMax,
        Face::Floor,
        Face::Ceiling,
    ];

    pub fn index(self) -> usize {
        self as usize
    }

    /// The world axis normal to the face (0 = x, 1 = y, 2 = z).
    pub fn normal_axis(self) -> usize {
        self.index() / 2
    }

    /// True for the face on the high side of its axis.
    pub fn is_high(self) -> bool {
        self.index() % 2 == 1
    }

    /// The world axes of the face's `u` and `v`.
    pub fn tangent_axes(self) -> (usize, usize) {
        match self.normal_axis() {
            0 => (1, 2),
            1 => (0, 2),
            _ => (0, 1),
        }
    }

    /// Its name in `render.json`.
    pub fn name(self) -> &'static str {
        ["x_min", "x_max", "y_min", "y_max", "floor", "ceiling"][self.index()]
    }

    /// The face a ray leaving the box along `axis` in direction `positive` exits through.
    pub fn exit(axis: usize, positive: bool) -> Face {
        Face::ALL[2 * axis + usize::from(positive)]
    }
}

/// The room: an axis-aligned box in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Room {
    pub lo_m: [f64; 3],
    pub hi_m: [f64; 3],
}

impl Room {
    /// Strictly inside (a point on a face or outside is not).
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        (0..3).all(|a| p[a] > self.lo_m[a] && p[a] < self.hi_m[a])
    }

    /// Extent of a face along its `u` and `v` \[m\].
    pub fn face_size_m(&self, face: Face) -> (f64, f64) {
        let (a, b) = face.tangent_axes();
        (self.hi_m[a] - self.lo_m[a], self.hi_m[b] - self.lo_m[b])
    }

    /// Face coordinates `(u, v)` of a world point on `face`.
    pub fn face_coordinates(&self, face: Face, p: &Vector3<f64>) -> (f64, f64) {
        let (a, b) = face.tangent_axes();
        (p[a] - self.lo_m[a], p[b] - self.lo_m[b])
    }
}

/// The room and the solids of one sequence's scene.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SceneLayout {
    pub environment: Environment,
    pub room: Room,
    pub solids: Vec<Solid>,
    /// Gates placed, and the times (s of the ground truth) their openings are centred on.
    pub gate_times_s: Vec<f64>,
    /// Outdoors: the tree line's mean height above the ground \[m\] (the map's
    /// `outdoor_treeline_height_m`).
    pub treeline_height_m: f64,
}

/// What a solid is (which texture it wears).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SolidKind {
    /// A bar or post of a racing gate.
    Gate,
    /// A pole, tree trunk or building block outdoors.
    Structure,
}

impl SolidKind {
    pub const ALL: [SolidKind; 2] = [SolidKind::Gate, SolidKind::Structure];

    pub fn index(self) -> usize {
        self as usize
    }
}

/// A box standing in the room: `half_extents_m` along its own axes, turned by `yaw_rad` about
/// the world z axis, centred at `center_m`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Solid {
    pub kind: SolidKind,
    pub center_m: [f64; 3],
    pub yaw_rad: f64,
    pub half_extents_m: [f64; 3],
}

impl Solid {
    /// Distance from a world point to the box (0 inside).
    pub fn distance_m(&self, p: &Vector3<f64>) -> f64 {
        let q = self.to_local(p);
        (0..3)
            .map(|a| (q[a].abs() - self.half_extents_m[a]).max(0.0).powi(2))
            .sum::<f64>()
            .sqrt()
    }

    /// A world point in the solid's frame (origin at its centre).
    pub fn to_local(&self, p: &Vector3<f64>) -> [f64; 3] {
        let d = p - Vector3::from(self.center_m);
        let (s, c) = self.yaw_rad.sin_cos();
        [c * d.x + s * d.y, -s * d.x + c * d.y, d.z]
    }

    /// Radius of the sphere around the centre that holds the box.
    pub fn bounding_radius_m(&self) -> f64 {
        self.half_extents_m
            .iter()
            .map(|h| h * h)
            .sum::<f64>()
            .sqrt()
    }
}

/// Extent of the texture every solid of a kind shares \[m\] (coordinates wrap into it).
pub const SOLID_TEXTURE_SIZE_M: f64 = 8.0;

/// The whole scene: the room, its six textures, the solids and theirs.
#[derive(Debug, Clone)]
pub struct RoomScene {
    pub room: Room,
    pub environment: Environment,
    /// Indexed by [`Face::index`].
    pub faces: Vec<FaceTexture>,
    pub solids: Vec<Solid>,
    /// Indexed by [`SolidKind::index`].
    pub solid_textures: Vec<FaceTexture>,
    /// The seed the textures were drawn from.
    pub seed: u64,
    /// The settings the scene was made with (its supersampling is the renderer's).
    pub config: RenderConfig,
}

impl RoomScene {
    /// An indoor room without solids, textured from `seed` (tests and simple scenes).
    pub fn with_room(room: Room, config: &RenderConfig, seed: u64) -> Result<RoomScene> {
        let layout = SceneLayout {
            environment: Environment::Indoor,
            room,
            solids: Vec::new(),
            gate_times_s: Vec::new(),
            treeline_height_m: 0.0,
        };
        Self::build(&layout, config, seed)
    }

    /// The scene of `layout`, textured from `seed`: indoors every face wears the hangar's
    /// look; outdoors the floor is the ground, the walls the tree line up to the layout's
    /// `treeline_height_m` above the floor with the sky above, the ceiling the sky.
    pub fn build(layout: &SceneLayout, config: &RenderConfig, seed: u64) -> Result<RoomScene> {
        config.validate()?;
        let (room, environment) = (layout.room, layout.environment);
        let ok = (0..3).all(|a| {
            room.lo_m[a].is_finite() && room.hi_m[a].is_finite() && room.hi_m[a] > room.lo_m[a]
        });
        if !ok {
            return Err(DataError::Config(format!(
                "render: room {:?} .. {:?} is not a finite box",
                room.lo_m, room.hi_m
            )));
        }
        let sky = SurfaceLook::uniform(config.sky_grey);
        let faces = Face::ALL
            .iter()
            .map(|&f| {
                let stream = TextureStream {
                    seed,
                    stream: 16 + f.index() as u64,
                };
                let (look, skyline) = match (environment, f) {
                    (Environment::Indoor, _) => (&config.hangar, None),
                    (Environment::Outdoor, Face::Floor) => (&config.ground, None),
                    (Environment::Outdoor, Face::Ceiling) => (&sky, None),
                    (Environment::Outdoor, _) => (&config.treeline, Some(layout.treeline_height_m)),
                };
                FaceTexture::generate(f.name(), room.face_size_m(f), look, config, stream, skyline)
            })
            .collect();
        let solid_textures = SolidKind::ALL
            .iter()
            .map(|&k| {
                let (name, look) = match k {
                    SolidKind::Gate => ("gate", &config.gate),
                    SolidKind::Structure => ("structure", &config.structure),
                };
                let stream = TextureStream {
                    seed,
                    stream: 24 + k.index() as u64,
                };
                let size = (SOLID_TEXTURE_SIZE_M, SOLID_TEXTURE_SIZE_M);
                FaceTexture::generate(name, size, look, config, stream, None)
            })
            .collect();
        Ok(RoomScene {
            room,
            environment,
            faces,
            solids: layout.solids.clone(),
            solid_textures,
            seed,
            config: config.clone(),
        })
    }

    pub fn texture(&self, face: Face) -> &FaceTexture {
        &self.faces[face.index()]
    }

    /// The first surface point the ray from `origin` along `direction` meets (a room face from
    /// inside, or a solid from outside), in f64: the true landmark behind a pixel. `None`
    /// from outside the room or for a zero direction.
    pub fn cast(&self, origin: &Vector3<f64>, direction: &Vector3<f64>) -> Option<Vector3<f64>> {
        let n = direction.norm();
        if !(self.room.contains(origin) && n > 0.0 && n.is_finite()) {
            return None;
        }
        let d = direction / n;
        let mut best = (0..3)
            .filter(|&a| d[a] != 0.0)
            .map(|a| {
                let wall = if d[a] > 0.0 {
                    self.room.hi_m[a]
                } else {
                    self.room.lo_m[a]
                };
                (wall - origin[a]) / d[a]
            })
            .fold(f64::INFINITY, f64::min);
        for s in &self.solids {
            let p = s.to_local(origin);
            let (sn, c) = s.yaw_rad.sin_cos();
            let dl = [c * d.x + sn * d.y, -sn * d.x + c * d.y, d.z];
            let (mut near, mut far) = (f64::NEG_INFINITY, f64::INFINITY);
            for k in 0..3 {
                let h = s.half_extents_m[k];
                if dl[k] == 0.0 {
                    if p[k].abs() > h {
                        near = f64::INFINITY;
                    }
                    continue;
                }
                let (t1, t2) = ((-h - p[k]) / dl[k], (h - p[k]) / dl[k]);
                near = near.max(t1.min(t2));
                far = far.min(t1.max(t2));
            }
            if near > 0.0 && near <= far && near < best {
                best = near;
            }
        }
        best.is_finite().then(|| origin + d * best)
    }

    /// The camera's distance to the nearest surface it could see (a room face or a solid), for
    /// the exposure's motion bound; ∞ outside the room.
    pub fn clearance_m(&self, p: &Vector3<f64>) -> f64 {
        if !self.room.contains(p) {
            return f64::INFINITY;
        }
        let walls = (0..3)
            .map(|a| (p[a] - self.room.lo_m[a]).min(self.room.hi_m[a] - p[a]))
            .fold(f64::INFINITY, f64::min);
        self.solids
            .iter()
            .map(|s| s.distance_m(p))
            .fold(walls, f64::min)
    }
}
