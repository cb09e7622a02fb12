//! The loss curves of a training run as a standalone SVG: train and validation loss against
//! the step (log-scaled when they span more than a decade), the learning rate on its own
//! axis on the right.

use plotters::prelude::*;

use super::{font, Drawn, PictureError, FONT};

const TRAIN: RGBColor = RGBColor(31, 119, 180);
const VALIDATION: RGBColor = RGBColor(214, 39, 40);
const LR: RGBColor = RGBColor(150, 150, 150);

/// The curves, each (step, value): losses that are not positive and finite are left out
/// (a log axis has no place for them).
#[derive(Debug, Clone, Default)]
pub struct Curves {
    pub train: Vec<(f64, f64)>,
    pub validation: Vec<(f64, f64)>,
    pub learning_rate: Vec<(f64, f64)>,
}

/// A loss value in three significant digits, without a float's noise (0.30000000000001).
fn short(v: f64) -> String {
    match v.abs() {
        0.0 => "0".into(),
        a if !(1e-3..1e4).contains(&a) => format!("{v:.1e}"),
        a => {
            let decimals = (2 - a.log10().floor() as i32).max(0) as usize;
            let s = format!("{v:.decimals$}");
            match s.contains('.') {
                true => s.trim_end_matches('0').trim_end_matches('.').to_string(),
                false => s,
            }
        }
    }
}

/// The SVG of `curves` under `title`.
pub fn loss_svg(curves: &Curves, title: &str) -> Result<String, PictureError> {
    font()?;
    let shown = |v: &[(f64, f64)]| -> Vec<(f64, f64)> {
        v.iter()
            .copied()
            .filter(|p| p.1.is_finite() && p.1 > 0.0)
            .collect()
    };
    let (train, validation) = (shown(&curves.train), shown(&curves.validation));
    let lr = &curves.learning_rate;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (760, 420)).into_drawing_area();
        root.fill(&WHITE).drawn()?;
        let losses = || train.iter().chain(&validation).map(|p| p.1);
        let (lo, hi) = losses().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
        if lo > hi {
            root.draw_text(
                &format!("{title}: no loss recorded yet"),
                &(FONT, 16).into_text_style(&root),
                (40, 200),
            )
            .drawn()?;
            root.present().drawn()?;
            drop(root);
            return Ok(svg);
        }
        let x_max = curves
            .train
            .iter()
            .chain(&curves.validation)
            .map(|p| p.0)
            .fold(1.0, f64::max);
        let lr_max = lr.iter().map(|p| p.1).fold(0.0, f64::max).max(1e-12) * 1.05;
        let mut builder = ChartBuilder::on(&root);
        builder
            .caption(title, (FONT, 18))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(64)
            .right_y_label_area_size(64);
        let decades = hi / lo > 10.0;
        // Log scale when the loss falls by more than a decade, else linear.
        let (lo, hi) = match decades {
            true => (lo / 1.2, hi * 1.2),
            false => (
                lo - (hi - lo).max(hi * 0.05) * 0.1,
                hi + (hi - lo).max(hi * 0.05) * 0.1,
            ),
        };
        macro_rules! draw {
            ($y:expr) => {{
                let mut chart = builder
                    .build_cartesian_2d(0.0..x_max, $y)
                    .drawn()?
                    .set_secondary_coord(0.0..x_max, 0.0..lr_max);
                chart
                    .configure_mesh()
                    .x_desc("step")
                    .x_label_formatter(&|v| format!("{v:.0}"))
                    .y_labels(8)
                    .y_label_formatter(&|v| short(*v))
                    .y_desc(match decades {
                        true => "loss (log scale)",
                        false => "loss",
                    })
                    .label_style((FONT, 12))
                    .axis_desc_style((FONT, 13))
                    .light_line_style(RGBColor(245, 245, 245))
                    .draw()
                    .drawn()?;
                chart
                    .configure_secondary_axes()
                    .y_desc("learning rate")
                    .y_label_formatter(&|v| match *v == 0.0 {
                        true => "0".to_string(),
                        false => format!("{v:.1e}"),
                    })
                    .label_style((FONT, 12))
                    .axis_desc_style((FONT, 13))
                    .draw()
                    .drawn()?;
                chart
                    .draw_secondary_series(LineSeries::new(lr.iter().copied(), LR.stroke_width(1)))
                    .drawn()?
                    .label("learning rate")
                    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], LR));
                for (name, color, points) in [
                    ("train", TRAIN, &train),
                    ("validation", VALIDATION, &validation),
                ] {
                    if !points.is_empty() {
                        chart
                            .draw_series(LineSeries::new(
                                points.iter().copied(),
                                color.stroke_width(2),
                            ))
                            .drawn()?
                            .label(name)
                            .legend(move |(x, y)| {
                                PathElement::new(vec![(x, y), (x + 20, y)], color)
                            });
                    }
                }
                chart
                    .configure_series_labels()
                    .position(SeriesLabelPosition::UpperRight)
                    .label_font((FONT, 13))
                    .background_style(WHITE.mix(0.85))
                    .border_style(RGBColor(200, 200, 200))
                    .draw()
                    .drawn()?;
            }};
        }
        match decades {
            true => draw!((lo..hi).log_scale()),
            false => draw!(lo..hi),
        }
        root.present().drawn()?;
    }
    Ok(svg)
}
