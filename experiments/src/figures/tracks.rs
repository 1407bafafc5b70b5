//! One camera frame with the front-end's tracks: the image (when there is one), each current
//! point coloured by its track length, and a line from its position in the previous frame.

use super::toolkit::{DrawResult, FONT, LABEL_PX, Swatch, TICK_PX, Y_LABEL_AREA, header, render};
use crate::error::{ExpError, Result};
use icd_data::image::GrayImage;
use plotters::prelude::*;
use std::path::Path;

/// Track-length classes [frames seen] and their colours, new tracks first (red → blue, as
/// VINS's `drawTrack` shades by length).
const LENGTH_CLASSES: [(u32, u32, RGBColor); 5] = [
    (1, 1, RGBColor(230, 25, 25)),
    (2, 4, RGBColor(255, 150, 0)),
    (5, 9, RGBColor(230, 220, 0)),
    (10, 19, RGBColor(40, 200, 60)),
    (20, u32::MAX, RGBColor(40, 120, 255)),
];

/// One tracked point of the drawn frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackPoint {
    pub u_px: f64,
    pub v_px: f64,
    /// Its position in the previous frame, when it was tracked from there.
    pub previous_px: Option<(f64, f64)>,
    /// Frames this track has been seen in, this one included.
    pub length: u32,
}

/// Everything the tracks figure shows.
#[derive(Debug, Clone)]
pub struct TracksFigure<'a> {
    pub title: String,
    /// How to read it (sequence, frame, time, front-end settings).
    pub subtitle: String,
    pub simulated: bool,
    pub width_px: u32,
    pub height_px: u32,
    /// The frame's image; `None` for simulated tracks, which have no pixels.
    pub image: Option<&'a GrayImage>,
    pub points: Vec<TrackPoint>,
}

/// Draws the tracks figure to `path` (PNG, written atomically).
pub fn plot_frame_tracks(path: &Path, fig: &TracksFigure) -> Result<()> {
    if fig.width_px == 0 || fig.height_px == 0 {
        return Err(ExpError::Input("tracks figure: empty image size".into()));
    }
    if let Some(img) = fig.image
        && (img.width != fig.width_px as usize || img.height != fig.height_px as usize)
    {
        return Err(ExpError::Input(format!(
            "tracks figure: image {}×{} but the frame is {}×{}",
            img.width, img.height, fig.width_px, fig.height_px
        )));
    }
    // 1700 px wide whatever the camera, so a 346-px Davis frame is readable and the subtitle
    // fits; the plot keeps the image's aspect (square pixels).
    const WIDTH_PX: u32 = 1700;
    let plot_w = (WIDTH_PX - Y_LABEL_AREA - 70) as f64;
    let plot_h = (fig.height_px as f64 * plot_w / fig.width_px as f64).round() as u32;
    let size = (WIDTH_PX, plot_h + 330);
    render(path, size, |root| draw(root, fig))
}

fn draw(root: &super::toolkit::Area, fig: &TracksFigure) -> DrawResult {
    let legend: Vec<(String, Swatch)> = LENGTH_CLASSES
        .iter()
        .map(|&(lo, hi, c)| {
            let n = fig
                .points
                .iter()
                .filter(|p| p.length >= lo && p.length <= hi)
                .count();
            let label = match (lo, hi) {
                (1, 1) => format!("new ({n})"),
                (lo, u32::MAX) => format!("≥ {lo} frames ({n})"),
                (lo, hi) => format!("{lo}–{hi} frames ({n})"),
            };
            (label, Swatch::Line(c))
        })
        .collect();
    let body = header(
        root,
        &fig.title,
        fig.simulated,
        Some(&fig.subtitle),
        &legend,
    )?;
    let (w, h) = (fig.width_px as f64, fig.height_px as f64);
    let mut chart = ChartBuilder::on(&body)
        .margin_right(30)
        .margin_left(20)
        .margin_top(10)
        .x_label_area_size(70)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(0.0..w, h..0.0)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("u [px]")
        .y_desc("v [px]")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .axis_desc_style((FONT, LABEL_PX))
        .label_style((FONT, TICK_PX))
        .draw()?;
    let area = chart.plotting_area();
    let (px_w, px_h) = area.dim_in_pixel();
    let pixels = area.strip_coord_spec();
    match fig.image {
        Some(img) => {
            // Nearest-neighbour blit of the image into the plotting area.
            for y in 0..px_h {
                let sy = ((y as f64 + 0.5) * h / px_h as f64) as usize;
                let row = img.row(sy.min(img.height - 1));
                for x in 0..px_w {
                    let sx = ((x as f64 + 0.5) * w / px_w as f64) as usize;
                    let g = row[sx.min(img.width - 1)];
                    pixels.draw_pixel((x as i32, y as i32), &RGBColor(g, g, g))?;
                }
            }
        }
        None => {
            pixels.fill(&RGBColor(235, 235, 235))?;
            let style = TextStyle::from((FONT, LABEL_PX).into_font()).color(&RGBColor(90, 90, 90));
            pixels.draw(&Text::new(
                "no image: simulated feature tracks (features.txt) have no pixels",
                (20, 20),
                style,
            ))?;
        }
    }
    let colour = |len: u32| {
        LENGTH_CLASSES
            .iter()
            .find(|(lo, hi, _)| len >= *lo && len <= *hi)
            .map_or(BLACK, |c| c.2)
    };
    for p in &fig.points {
        if let Some(prev) = p.previous_px {
            area.draw(&PathElement::new(
                vec![prev, (p.u_px, p.v_px)],
                colour(p.length).stroke_width(3),
            ))?;
        }
    }
    for p in &fig.points {
        let c = colour(p.length);
        area.draw(&Circle::new((p.u_px, p.v_px), 7, BLACK.stroke_width(4)))?;
        area.draw(&Circle::new((p.u_px, p.v_px), 7, c.stroke_width(2)))?;
    }
    Ok(())
}
