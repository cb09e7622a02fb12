//! A run's loss curve as a standalone SVG (`loss.svg` beside the model).

use crate::model::policy::checkpoint::LossPoint;
use crate::picture::{loss_svg, Curves, PictureError};

/// Train and validation loss and the learning rate against the step, under `title`.
pub fn svg(points: &[LossPoint], title: &str) -> Result<String, PictureError> {
    let curves = Curves {
        train: points.iter().map(|p| (p.step as f64, p.train)).collect(),
        validation: points
            .iter()
            .filter_map(|p| Some((p.step as f64, p.validation?)))
            .collect(),
        learning_rate: points.iter().map(|p| (p.step as f64, p.lr)).collect(),
    };
    loss_svg(&curves, title)
}
