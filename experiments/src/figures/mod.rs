//! PNG figures with plotters (bitmap backend, DejaVu Sans embedded and registered once, so the
//! output does not depend on system fonts and needs no system libraries).
//!
//! * [`plot_xyz_bands`]: x/y/z of ground truth vs prediction over time with ±1σ bands, three
//!   stacked panels (the paper's Fig. 3).
//! * [`plot_trajectories`]: top view (x–y, equal aspect) of ground truth and estimates plus
//!   per-axis panels over time (the paper's Fig. 4); with `blackout_s` set, the blackout
//!   interval is shaded in the time panels and the estimates' blackout stretch is traced in
//!   grey under them in the top view (the paper's Fig. 5).
//! * [`plot_training_curves`]: per-term losses (log y) and learning rate against epoch, with
//!   the phase boundary, from a training run's metrics CSV ([`TrainingMetrics`]).
//! * [`plot_calibration_panels`]: expected vs observed coverage of the predicted σ per axis,
//!   one panel per network with its raw and calibrated σ.
//! * [`plot_log_lines`]: values on a log y axis against a numeric or categorical x, one
//!   marked line (or marker set) per series (the ablation and the blackout-length sweep).
//!
//! * [`plot_frame_tracks`]: one camera frame with the front-end's tracks (points coloured by
//!   track length, lines from their previous positions), over the image when there is one.
//!
//! Every figure has a title, axis labels with units and a legend. Legends are drawn in a row
//! under the title rather than inside the plot, so they can never hide data; a
//! "SIMULATED DATA" line is added under the title when the data is simulated. Files are
//! rendered to a hidden temporary `.png` beside the target and renamed over it, so a reader
//! never sees a partial image. Lines are 2 px on figures rendered at about twice the print
//! size, which avoids the gaps plotters' bitmap backend leaves on steep 2 px segments at
//! small sizes.
//!
//! `toolkit` holds what every figure shares; one file per figure family.

mod calibration;
mod log_lines;
mod log_rows;
mod toolkit;
mod tracks;
mod training;
mod trajectories;
mod xyz_bands;

pub use calibration::{
    CalibrationPanel, ErrorSigmaPanel, plot_calibration_panels, plot_error_vs_sigma,
};
pub use log_lines::{LogLineSeries, LogLinesFigure, plot_log_lines};
pub use log_rows::{LogRowsFigure, LogRowsSeries, RowValues, plot_log_rows};
pub use toolkit::{BASELINE_COLOR, GT_COLOR, ICD_COLOR, METHOD_COLORS, PRED_COLOR};
pub use tracks::{TrackPoint, TracksFigure, plot_frame_tracks};
pub use training::{TrainingCurvesOptions, TrainingMetrics, plot_training_curves};
pub use trajectories::{NamedTrajectory, TrajectoryFigure, plot_trajectories};
pub use xyz_bands::{XyzBandsFigure, plot_xyz_bands};

use std::path::Path;

/// Checks that a file is a PNG of at least `min_bytes` (used by tests and by report writers
/// to refuse linking a broken figure).
pub fn is_nontrivial_png(path: &Path, min_bytes: u64) -> bool {
    const SIG: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];
    match std::fs::read(path) {
        Ok(b) => b.len() as u64 >= min_bytes && b.starts_with(&SIG),
        Err(_) => false,
    }
}
