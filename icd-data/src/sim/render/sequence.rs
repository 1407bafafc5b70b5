//! Rendering the images of a simulated sequence directory (SIMULATED): one PNG per frame of
//! `images.txt`, the list rewritten to name them, and `render.json` (see the parent module).
//!
//! Only directories written by `icd-data synth` (a `sim.json` saying `"simulated": true`) are
//! rendered into: a real recording's `images.txt` is never rewritten.

use super::RenderConfig;
use super::exposure::{add_pixel_noise, expose_frame};
use super::frame::{CameraRays, finish_frame};
use super::scene::RoomScene;
use super::scene::SceneLayout;
use super::texture::{Blob, FaceTexture, Patch, PlaneWave, Skyline};
use crate::dataset::{CALIBRATION_FILE, read_calibration, read_groundtruth, sequence_name};
use crate::error::{DataError, Result};
use crate::formats::{SIMULATED_BANNER, uzh, write_atomic};
use crate::image::GrayImage;
use crate::sim::camera::LandmarkMapConfig;
use crate::sim::racing::Environment;
use crate::sim::synth::fnv1a;
use crate::types::interpolate_pose;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The render record written beside `sim.json`.
pub const RENDER_JSON: &str = "render.json";

/// Directory of the rendered frames, relative to the sequence directory.
pub const IMAGE_DIR: &str = "img";

/// What [`render_sequence_images`] did.
#[derive(Debug, Clone, Serialize)]
pub struct RenderSummary {
    pub name: String,
    pub dir: PathBuf,
    pub frames: usize,
    /// Frames whose time (plus the clock offset) falls outside the ground truth: rendered at
    /// the nearest ground-truth end.
    pub frames_outside_groundtruth: usize,
    /// Frames whose camera was not inside the room (uniform mid-grey images).
    pub frames_outside_room: usize,
    pub texture_seed: u64,
    /// Wall time to build the room's textures and lift the camera's rays \[s\].
    pub scene_s: f64,
    /// Wall time to render, encode and write every frame \[s\].
    pub frames_s: f64,
    /// Render time alone per frame, summed over the workers \[ms\] (one core's cost).
    pub render_ms_per_frame: f64,
    /// Encode and write time per frame, summed over the workers \[ms\].
    pub write_ms_per_frame: f64,
    pub jobs: usize,
}

#[derive(Serialize)]
struct FaceRecord<'a> {
    surface: &'a str,
    size_m: (f64, f64),
    texel_m: f64,
    raster_levels: usize,
    mean_grey: f64,
    waves: &'a [PlaneWave],
    envelope: &'a [PlaneWave],
    poor_below_std: f64,
    poor_contrast: f64,
    patches: &'a [Patch],
    blobs: &'a [Blob],
    edge_m: f64,
    skyline: &'a Option<Skyline>,
}

impl<'a> FaceRecord<'a> {
    fn of(f: &'a FaceTexture) -> Self {
        FaceRecord {
            surface: &f.name,
            size_m: f.size_m,
            texel_m: f.texel_m(),
            raster_levels: f.levels(),
            mean_grey: f.mean_grey,
            waves: &f.waves,
            envelope: &f.envelope,
            poor_below_std: f.poor_below_std,
            poor_contrast: f.poor_contrast,
            patches: &f.patches,
            blobs: &f.blobs,
            edge_m: f.edge_m,
            skyline: &f.skyline,
        }
    }
}

#[derive(Serialize)]
struct RenderRecord<'a> {
    simulated: bool,
    generator: String,
    sequence: &'a str,
    description: &'static str,
    image_formation: &'a str,
    /// Sub-frame instants per frame on average, and frames that wanted more than the cap.
    subframes_mean: f64,
    frames_subframes_capped: usize,
    config: &'a RenderConfig,
    texture_seed: u64,
    randomness: &'static str,
    camera_pose: &'static str,
    exposure_s: f64,
    exposure_source: &'a str,
    layout: &'a SceneLayout,
    faces: Vec<FaceRecord<'a>>,
    solid_textures: Vec<FaceRecord<'a>>,
    frames: usize,
    frames_outside_groundtruth: usize,
    frames_outside_room: usize,
    images: String,
}

/// What the renderer needs from a simulated sequence's `sim.json`.
#[derive(Debug, Clone)]
pub struct SimFacts {
    pub name: String,
    pub environment: Environment,
    pub map: LandmarkMapConfig,
    /// The simulator's exposure time for the sequence's environment \[s\] and its source.
    pub exposure_s: f64,
    pub exposure_source: String,
}

/// Reads [`SimFacts`] from `dir/sim.json`; refuses a directory that is not simulated.
pub fn sim_facts(dir: &Path) -> Result<SimFacts> {
    let path = dir.join("sim.json");
    if !path.is_file() {
        return Err(DataError::Layout {
            path: dir.to_path_buf(),
            message: "has no sim.json: not a simulated sequence; refusing to render into it".into(),
        });
    }
    let v: serde_json::Value = crate::formats::read_json(&path, "not valid JSON")?;
    if v.get("simulated") != Some(&serde_json::Value::Bool(true)) {
        return Err(DataError::Layout {
            path,
            message: "does not say \"simulated\": true; refusing to render into its sequence"
                .into(),
        });
    }
    let field = |what: &str, message: String| DataError::Layout {
        path: path.clone(),
        message: format!("{what}: {message}"),
    };
    let dir_name = crate::dataset::directory_name(dir).unwrap_or_default();
    let name = v
        .get("sequence")
        .and_then(|s| s.as_str())
        .map(str::to_string)
        .unwrap_or_else(|| sequence_name(&dir_name));
    let environment: Environment = match v.get("environment") {
        Some(e) => serde_json::from_value(e.clone())
            .map_err(|e| field("environment", format!("not indoor/outdoor: {e}")))?,
        None => Environment::Indoor,
    };
    let camera = v.pointer("/config/camera");
    let map: LandmarkMapConfig = match camera.and_then(|c| c.get("map")) {
        Some(m) => serde_json::from_value(m.clone())
            .map_err(|e| field("config.camera.map", e.to_string()))?,
        None => LandmarkMapConfig::default(),
    };
    let key = match environment {
        Environment::Indoor => "exposure_indoor_s",
        Environment::Outdoor => "exposure_outdoor_s",
    };
    let exposure_s = camera
        .and_then(|c| c.get(key))
        .and_then(|x| x.as_f64())
        .ok_or_else(|| field(&format!("config.camera.{key}"), "missing".into()))?;
    let source = v
        .pointer(&format!("/parameter_sources/camera.{key}"))
        .and_then(|x| x.as_str())
        .unwrap_or("no source recorded");
    Ok(SimFacts {
        name,
        environment,
        map,
        exposure_s,
        exposure_source: format!("sim.json config.camera.{key} = {exposure_s} s: {source}"),
    })
}

/// A sequence's scene, as the renderer builds it (the evaluation rebuilds it from
/// `render.json`'s `config` to find what a pixel saw).
#[derive(Debug, Clone)]
pub struct SequenceScene {
    pub facts: SimFacts,
    pub layout: SceneLayout,
    pub scene: RoomScene,
    pub texture_seed: u64,
}

/// The scene of the simulated sequence in `dir` under `config`: the layout around its ground
/// truth, textured from `texture_seed(config.seed, name)`.
pub fn scene_for_sequence(dir: &Path, config: &RenderConfig) -> Result<SequenceScene> {
    config.validate()?;
    let facts = sim_facts(dir)?;
    let groundtruth = read_groundtruth(&dir.join("groundtruth.txt"))?;
    let map = config.map.clone().unwrap_or_else(|| facts.map.clone());
    let seed = texture_seed(config.seed, &facts.name);
    let layout = SceneLayout::for_trajectory(facts.environment, &map, &groundtruth, config, seed)?;
    let scene = RoomScene::build(&layout, config, seed)?;
    Ok(SequenceScene {
        facts,
        layout,
        scene,
        texture_seed: seed,
    })
}

/// The renderer settings a rendered sequence's `render.json` records (`None` when the
/// sequence has no `render.json`).
pub fn read_render_config(dir: &Path) -> Result<Option<RenderConfig>> {
    let path = dir.join(RENDER_JSON);
    if !path.is_file() {
        return Ok(None);
    }
    let v: serde_json::Value = crate::formats::read_json(&path, "not valid JSON")?;
    let config = v.get("config").cloned().ok_or_else(|| DataError::Layout {
        path: path.clone(),
        message: "has no \"config\"".into(),
    })?;
    serde_json::from_value(config)
        .map(Some)
        .map_err(|e| DataError::Layout {
            path,
            message: format!("config: {e}"),
        })
}

/// What `config` makes of a frame, in words (`images.txt`'s note, `render.json`).
fn image_formation(config: &RenderConfig) -> String {
    let e = &config.exposure;
    let exposure_s = e.exposure_s.unwrap_or(0.0);
    let blur = if exposure_s > 0.0 {
        format!(
            "motion blur over a {:.1}-ms exposure centred on the frame time (sub-frame instants ≤ {} px of image motion apart, at most {})",
            exposure_s * 1e3,
            e.blur_step_px,
            e.max_subframes
        )
    } else {
        "no motion blur (one instant per frame)".to_string()
    };
    let noise = match e.noise {
        Some(n) => format!(
            "shot and read noise (full well {} e-, read noise {:.1} e-)",
            n.full_well_e, n.read_noise_e
        ),
        None => "no noise".to_string(),
    };
    let vignetting = match config.vignetting_exponent {
        Some(k) => format!("; vignetting cos^{k} θ"),
        None => String::new(),
    };
    format!("{blur}; {noise}{vignetting}; 8-bit quantisation")
}

/// The texture seed of a sequence: `seed XOR FNV-1a(name)`, as `synth`'s random streams.
pub fn texture_seed(seed: u64, sequence: &str) -> u64 {
    seed ^ fnv1a(sequence)
}

/// 8-bit grayscale PNG bytes of an image.
pub fn encode_png(image: &GrayImage, path_for_errors: &Path) -> Result<Vec<u8>> {
    let err = |e: png::EncodingError| DataError::Layout {
        path: path_for_errors.to_path_buf(),
        message: format!("cannot encode PNG: {e}"),
    };
    let mut out = Vec::with_capacity(image.data.len());
    {
        let mut encoder = png::Encoder::new(&mut out, image.width as u32, image.height as u32);
        encoder.set_color(png::ColorType::Grayscale);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header().map_err(err)?;
        writer.write_image_data(&image.data).map_err(err)?;
        writer.finish().map_err(err)?;
    }
    Ok(out)
}

/// The comment lines of the old `images.txt` worth keeping (the sequence line), without the
/// banner, the placeholder note, an earlier render note and the column header.
fn kept_comments(images_txt: &Path) -> Result<Vec<String>> {
    let text = std::fs::read_to_string(images_txt).map_err(|e| DataError::io(images_txt, e))?;
    Ok(text
        .lines()
        .take_while(|l| l.starts_with('#'))
        .filter(|l| {
            *l != SIMULATED_BANNER
                && !l.starts_with("# no image files exist")
                && !l.starts_with("# images rendered")
                && !l.starts_with("# id timestamp")
        })
        .map(str::to_string)
        .collect())
}

/// The frames of one sequence to render and write, shared by the worker threads.
struct FrameJob<'a> {
    config: &'a RenderConfig,
    /// Seed of the per-frame pixel-noise streams (the texture seed).
    seed: u64,
    dir: &'a Path,
    frames: &'a [uzh::ImageEntry],
    names: &'a [String],
    scene: &'a RoomScene,
    rays: &'a CameraRays,
    groundtruth: &'a [crate::PoseSample],
    camera: &'a crate::CameraCalibration,
}

/// What rendering the frames counted and cost.
struct FrameCounts {
    outside_groundtruth: usize,
    outside_room: usize,
    workers: usize,
    frames_s: f64,
    render_ns: usize,
    write_ns: usize,
    /// Sub-frame instants over all frames, and frames whose motion wanted more than the cap.
    subframes: usize,
    capped: usize,
}

impl FrameJob<'_> {
    /// Renders and writes every frame on `jobs` threads; the first error stops them all.
    fn run(&self, jobs: usize, progress: &(dyn Fn(usize, usize) + Sync)) -> Result<FrameCounts> {
        let Self {
            config,
            seed,
            dir,
            frames,
            names,
            scene,
            rays,
            groundtruth,
            camera,
        } = *self;
        let (t_first, t_last) = match (groundtruth.first(), groundtruth.last()) {
            (Some(a), Some(b)) => (a.t_s, b.t_s),
            _ => {
                return Err(DataError::Config(
                    "rendering needs ground-truth poses".into(),
                ));
            }
        };
        let last = groundtruth[groundtruth.len() - 1];
        let t_imu_cam = camera.imu_from_cam();
        let shift = camera.timeshift_cam_imu_s;
        let outside_gt = AtomicUsize::new(0);
        let outside_room = AtomicUsize::new(0);
        let next = AtomicUsize::new(0);
        let done = AtomicUsize::new(0);
        let render_ns = AtomicUsize::new(0);
        let write_ns = AtomicUsize::new(0);
        let subframes = AtomicUsize::new(0);
        let capped = AtomicUsize::new(0);
        // T_world_cam at IMU time t, clamped to the ground truth.
        let pose_at = |t: f64| {
            let t = t.clamp(t_first, t_last);
            interpolate_pose(groundtruth, t).unwrap_or(last).isometry() * t_imu_cam
        };
        let gains = config.vignetting_exponent.map(|k| rays.vignetting_gains(k));
        let first_error: Mutex<Option<DataError>> = Mutex::new(None);
        let workers = jobs.clamp(1, frames.len().max(1));
        let frames_started = std::time::Instant::now();
        std::thread::scope(|scope| {
            for _ in 0..workers {
                scope.spawn(|| {
                    let mut acc = vec![0.0f32; rays.width() * rays.height()];
                    loop {
                        let i = next.fetch_add(1, Ordering::SeqCst);
                        if i >= frames.len() {
                            break;
                        }
                        if first_error.lock().map(|e| e.is_some()).unwrap_or(true) {
                            break;
                        }
                        let t0 = std::time::Instant::now();
                        // t_imu = t_cam + timeshift_cam_imu (Kalibr); clamped to the ground truth.
                        let t = frames[i].t_s + shift;
                        if !(t >= t_first && t <= t_last) {
                            outside_gt.fetch_add(1, Ordering::Relaxed);
                        }
                        acc.iter_mut().for_each(|a| *a = 0.0);
                        let ex = expose_frame(scene, rays, &pose_at, t, &config.exposure, &mut acc);
                        if !ex.inside_room {
                            outside_room.fetch_add(1, Ordering::Relaxed);
                        }
                        subframes.fetch_add(ex.subframes, Ordering::Relaxed);
                        capped.fetch_add(ex.capped as usize, Ordering::Relaxed);
                        if let Some(g) = &gains {
                            acc.iter_mut().zip(g).for_each(|(a, g)| *a *= g);
                        }
                        if let Some(noise) = &config.exposure.noise {
                            add_pixel_noise(&mut acc, noise, &mut noise_rng(seed, i));
                        }
                        let image = finish_frame(&acc, rays.width(), rays.height())
                            .expect("one value per pixel");
                        let t1 = std::time::Instant::now();
                        let path = dir.join(&names[i]);
                        let r = encode_png(&image, &path).and_then(|b| write_atomic(&path, &b));
                        let t2 = std::time::Instant::now();
                        render_ns.fetch_add((t1 - t0).as_nanos() as usize, Ordering::Relaxed);
                        write_ns.fetch_add((t2 - t1).as_nanos() as usize, Ordering::Relaxed);
                        if let Err(e) = r {
                            if let Ok(mut slot) = first_error.lock() {
                                slot.get_or_insert(e);
                            }
                            break;
                        }
                        progress(done.fetch_add(1, Ordering::SeqCst) + 1, frames.len());
                    }
                });
            }
        });
        if let Some(e) = first_error.into_inner().ok().flatten() {
            return Err(e);
        }
        let frames_s = frames_started.elapsed().as_secs_f64();
        Ok(FrameCounts {
            outside_groundtruth: outside_gt.load(Ordering::SeqCst),
            outside_room: outside_room.load(Ordering::SeqCst),
            workers,
            frames_s,
            render_ns: render_ns.load(Ordering::SeqCst),
            write_ns: write_ns.load(Ordering::SeqCst),
            subframes: subframes.load(Ordering::SeqCst),
            capped: capped.load(Ordering::SeqCst),
        })
    }
}

/// The pixel-noise stream of frame `index`: ChaCha8 seeded with the texture seed on stream
/// `32 + index` (independent of the order and the threads frames are rendered in).
fn noise_rng(seed: u64, index: usize) -> rand_chacha::ChaCha8Rng {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(32 + index as u64);
    rng
}

/// Renders one PNG per frame of the simulated sequence in `dir` (written by `icd-data
/// synth`), rewrites its `images.txt` to name them and writes `render.json`. `jobs` worker
/// threads render frames in parallel; `progress(done, total)` is called after each frame.
/// Every file is written atomically, and `images.txt` only after every image exists.
pub fn render_sequence_images(
    dir: &Path,
    config: &RenderConfig,
    jobs: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<RenderSummary> {
    config.validate()?;
    let calibration_path = dir.join(CALIBRATION_FILE);
    let camera = read_calibration(&calibration_path)?
        .camera
        .ok_or_else(|| DataError::Layout {
            path: calibration_path.clone(),
            message: "has no camera: nothing to render".into(),
        })?;
    let groundtruth = read_groundtruth(&dir.join("groundtruth.txt"))?;
    if groundtruth.is_empty() {
        return Err(DataError::Layout {
            path: dir.join("groundtruth.txt"),
            message: "has no poses: the camera cannot be placed".into(),
        });
    }
    let images_txt = dir.join("images.txt");
    let frames = uzh::read_images(&images_txt)?.data;
    let comments = kept_comments(&images_txt)?;

    let started = std::time::Instant::now();
    let built = scene_for_sequence(dir, config)?;
    let (name, seed, scene) = (built.facts.name.clone(), built.texture_seed, &built.scene);
    // The exposure: as asked, else the simulator's for the sequence's environment.
    let mut resolved = config.clone();
    let exposure_source = match config.exposure.exposure_s {
        Some(e) => format!("set for this render: {e} s"),
        None => {
            resolved.exposure.exposure_s = Some(built.facts.exposure_s);
            built.facts.exposure_source.clone()
        }
    };
    let config = &resolved;
    let rays = CameraRays::new(&camera, config.supersampling)?;
    let scene_s = started.elapsed().as_secs_f64();

    let names: Vec<String> = (0..frames.len())
        .map(|i| format!("{IMAGE_DIR}/frame_{i:06}.png"))
        .collect();
    let job = FrameJob {
        config,
        seed,
        dir,
        frames: &frames,
        names: &names,
        scene,
        rays: &rays,
        groundtruth: &groundtruth,
        camera: &camera,
    };
    let counts = job.run(jobs, progress)?;
    let (n_gt, n_room, workers, frames_s) = (
        counts.outside_groundtruth,
        counts.outside_room,
        counts.workers,
        counts.frames_s,
    );
    let (render_ns, write_ns) = (counts.render_ns, counts.write_ns);

    let times: Vec<f64> = frames.iter().map(|f| f.t_s).collect();
    let formation = image_formation(config);
    let note = format!(
        "# images rendered by icd-data render (SIMULATED): the landmark map's {} scene with {} gates, texture seed {seed}; {formation}; see {RENDER_JSON}",
        match built.layout.environment {
            Environment::Indoor => "hangar",
            Environment::Outdoor => "outdoor",
        },
        built.layout.gate_times_s.len()
    );
    let mut header: Vec<&str> = vec![SIMULATED_BANNER];
    header.extend(comments.iter().map(String::as_str));
    header.push(&note);
    uzh::write_images(&images_txt, &times, &names, &header)?;

    let record = RenderRecord {
        simulated: true,
        generator: format!("icd-data {} renderer", env!("CARGO_PKG_VERSION")),
        sequence: &name,
        description: "SIMULATED camera images: a render of the landmark map's scene around the ground-truth trajectory (the hangar, or the ground, tree line and sky outdoors; racing gates; outdoor structures), procedural textures with a 1/f spectrum, a contrast envelope, rectangles and blobs, mip-mapped, n×n rays per pixel; image formation as in `image_formation`",
        image_formation: &formation,
        subframes_mean: counts.subframes as f64 / frames.len().max(1) as f64,
        frames_subframes_capped: counts.capped,
        config,
        texture_seed: seed,
        randomness: "texture_seed = config.seed XOR FNV-1a(sequence name); ChaCha8Rng streams: 16 + room face index (x_min, x_max, y_min, y_max, floor, ceiling), 24 + solid kind (gate, structure) for the textures, 40 for the outdoor structures' placement, 32 + frame index for the pixel noise; gates are placed deterministically from the ground truth",
        camera_pose: "T_world_cam = T_world_imu(t_cam + timeshift_cam_imu) × T_imu_cam: groundtruth.txt interpolated (linear position, slerp orientation), calibration.json's camera; frames inside a blackout are rendered too (the estimator applies blackouts)",
        exposure_s: config.exposure.exposure_s.unwrap_or(0.0),
        exposure_source: &exposure_source,
        layout: &built.layout,
        faces: scene.faces.iter().map(FaceRecord::of).collect(),
        solid_textures: scene.solid_textures.iter().map(FaceRecord::of).collect(),
        frames: frames.len(),
        frames_outside_groundtruth: n_gt,
        frames_outside_room: n_room,
        images: format!(
            "{IMAGE_DIR}/frame_NNNNNN.png, one per images.txt line (NNNNNN = line index), {}x{} 8-bit gray",
            camera.width_px, camera.height_px
        ),
    };
    let json = serde_json::to_string_pretty(&record)
        .map_err(|e| DataError::Config(format!("{RENDER_JSON}: {e}")))?;
    write_atomic(&dir.join(RENDER_JSON), format!("{json}\n").as_bytes())?;

    let n = frames.len().max(1) as f64;
    Ok(RenderSummary {
        name,
        dir: dir.to_path_buf(),
        frames: frames.len(),
        frames_outside_groundtruth: n_gt,
        frames_outside_room: n_room,
        texture_seed: seed,
        scene_s,
        frames_s,
        render_ms_per_frame: render_ns as f64 / n / 1e6,
        write_ms_per_frame: write_ns as f64 / n / 1e6,
        jobs: workers,
    })
}
