//! Pictures for people: a window as the model sees it, sampled futures against the recorded
//! one, loss curves. Drawn with `plotters`; text in the Ubuntu font that is compiled into
//! the binary (`epaint_default_fonts`), so a PNG reads the same on a robot without fonts, and
//! set by its own glyph metrics (`typeset`).

mod loss;
mod panel;
mod sample;
mod typeset;
mod window;

pub use loss::{loss_svg, Curves};
pub use panel::game_state_rgb;
pub use sample::sample_picture;
pub use window::window_picture;

/// A drawn picture and what it shows (for tests and tools: the panels' titles in order, the
/// legend's entries).
#[derive(Debug, Clone)]
pub struct Picture {
    pub image: image::RgbImage,
    pub panels: Vec<String>,
    pub legend: Vec<String>,
}

/// Drawing failed (the font, or a backend error).
#[derive(Debug, thiserror::Error)]
#[error("drawing the picture: {0}")]
pub struct PictureError(String);

/// `plotters`' errors, each its own type, as a [`PictureError`].
trait Drawn<T> {
    fn drawn(self) -> Result<T, PictureError>;
}

impl<T, E: std::fmt::Display> Drawn<T> for Result<T, E> {
    fn drawn(self) -> Result<T, PictureError> {
        self.map_err(|e| PictureError(e.to_string()))
    }
}

/// The family every text is drawn in, and its font: Ubuntu Light, whose proportional digits
/// and point read as numbers at an axis label's 11 px.
const FONT: &str = "sans-serif";
const FONT_DATA: &[u8] = epaint_default_fonts::UBUNTU_LIGHT;

/// Registers the embedded font with `plotters`, once per process.
fn font() -> Result<(), PictureError> {
    static FONT_REGISTERED: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    FONT_REGISTERED
        .get_or_init(|| {
            plotters::style::register_font(FONT, plotters::style::FontStyle::Normal, FONT_DATA)
                .map_err(|_| "the embedded font does not parse".to_string())
        })
        .clone()
        .map_err(PictureError)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::joints::{CANONICAL_JOINTS, JOINT_COUNT};
    use crate::recording::GameState;
    use crate::window::{OrientationRep, Window, WindowSpec};

    /// A window with moving joints, its oldest `padded` steps padding, frames of one colour
    /// each (the second padded).
    fn window(padded: usize) -> (Window, WindowSpec) {
        let spec = WindowSpec {
            history: 50,
            target: 10,
            image_history: 4,
            image_size: 32,
            orientation: OrientationRep::RollPitch,
            ..Default::default()
        };
        let (h, f, k) = (spec.history, spec.target, spec.image_history);
        let wave = |t: usize, j: usize| (t as f32 * 0.1 + j as f32).sin() * 0.3;
        let rows = |n: usize, shift: usize| -> Vec<f32> {
            (0..n * JOINT_COUNT)
                .map(|i| wave(i / JOINT_COUNT + shift, i % JOINT_COUNT))
                .collect()
        };
        let side = spec.image_size as usize;
        let images = (0..k)
            .flat_map(|s| {
                [
                    [200u8, 30, 30],
                    [30, 200, 30],
                    [30, 30, 200],
                    [200, 200, 30],
                ][s]
                    .repeat(side * side)
            })
            .collect();
        let w = Window {
            recording: 0,
            tick: 500,
            tick_time_ns: 10_000_000_000,
            joint_state: rows(h, 0),
            joint_command_history: rows(h, 2),
            orientation: (0..2 * h).map(|i| 0.05 * (i as f32 * 0.2).cos()).collect(),
            pad: (0..h).map(|t| t < padded).collect(),
            game_state: GameState::Playing,
            image_times_ns: (0..k)
                .map(|s| (s != 1).then(|| 10_000_000_000 - (k - s) as i64 * 100_000_000))
                .collect(),
            images,
            features: Vec::new(),
            target: rows(f, h + 2),
        };
        (w, spec)
    }

    fn count(image: &image::RgbImage, rgb: [u8; 3]) -> usize {
        image.pixels().filter(|p| p.0 == rgb).count()
    }

    fn dark(image: &image::RgbImage, rows: std::ops::Range<u32>) -> usize {
        rows.flat_map(|y| (0..image.width()).map(move |x| (x, y)))
            .filter(|&(x, y)| image.get_pixel(x, y).0.iter().all(|&c| c < 100))
            .count()
    }

    /// The ink columns of `text` drawn in `size` px, through [`typeset::Typeset`] or by
    /// plotters alone: runs of columns with a dark pixel.
    fn ink_runs_at(text: &str, size: u32, typeset: bool) -> Vec<std::ops::Range<u32>> {
        use plotters::prelude::*;
        font().unwrap();
        let (w, h) = (240u32, 40u32);
        let mut buf = vec![255u8; (w * h * 3) as usize];
        {
            let backend = BitMapBackend::with_buffer(&mut buf, (w, h));
            let style = (FONT, size).into_font().color(&BLACK);
            if typeset {
                let root = typeset::Typeset::new(backend, FONT_DATA)
                    .unwrap()
                    .into_drawing_area();
                root.draw_text(text, &style, (4, 4)).unwrap();
            } else {
                let root = backend.into_drawing_area();
                root.draw_text(text, &style, (4, 4)).unwrap();
            }
        }
        let image = image::RgbImage::from_raw(w, h, buf).unwrap();
        let inked = |x: u32| (0..h).any(|y| image.get_pixel(x, y).0.iter().all(|&c| c < 160));
        let mut runs: Vec<std::ops::Range<u32>> = Vec::new();
        for x in 0..w {
            match runs.last_mut() {
                Some(r) if inked(x) && r.end == x => r.end = x + 1,
                _ if inked(x) => runs.push(x..x + 1),
                _ => {}
            }
        }
        runs
    }

    /// The sizes the pictures' text comes in.
    const SIZES: [u32; 4] = [11, 13, 15, 18];

    /// "0.20", not "0. 20": the decimal point sits between its digits, the space after it no
    /// wider than the one between two digits (plotters draws each glyph from its ink's left
    /// edge, ignoring its side bearing, so a narrow glyph in a wide cell shifts left).
    #[test]
    fn a_decimal_point_sits_between_its_digits() {
        for size in SIZES {
            let runs = ink_runs_at("0.20", size, true);
            assert_eq!(runs.len(), 4, "{size} px: {runs:?}");
            let gap = |k: usize| runs[k + 1].start - runs[k].end;
            let (before, after, digits) = (gap(0), gap(1), gap(2));
            assert!(
                after <= digits + 1,
                "{size} px: {after} px after the point, {digits} between digits"
            );
            assert!(
                before.abs_diff(after) <= 1,
                "{size} px: {before} px before the point, {after} after"
            );
        }
    }

    /// Every letter its own ink at every size, "command" not "comman d" with "co" touching:
    /// plotters' own drawing runs letters into each other here (the check that this test
    /// can fail), the typeset text does not.
    #[test]
    fn letters_stand_apart_at_every_size() {
        let apart = |typeset: bool| {
            SIZES.iter().all(|&size| {
                ["command", "window 200", "-2.0 s"].iter().all(|text| {
                    let glyphs = text.chars().filter(|c| *c != ' ').count();
                    ink_runs_at(text, size, typeset).len() == glyphs
                })
            })
        };
        assert!(apart(true));
        assert!(
            !apart(false),
            "plotters alone kept every letter apart: the test shows nothing"
        );
    }

    #[test]
    fn a_window_picture_has_every_joint_a_legend_text_and_its_frames() {
        let (w, spec) = window(20);
        let p = window_picture(&w, &spec, "recording r, window 500").unwrap();
        let mut expected = vec!["orientation".to_string(), "game state".to_string()];
        expected.extend(CANONICAL_JOINTS.iter().map(|s| s.to_string()));
        assert_eq!(p.panels, expected);
        assert_eq!(
            p.legend,
            [
                "joint state",
                "joint command",
                "target (the recorded future)"
            ]
        );
        assert_eq!(p.image.width(), 1200);
        assert_eq!(p.image.height(), 56 + 112 + 24 + 130 + 34 + 5 * 170);
        // The title is text: the font rendered.
        assert!(dark(&p.image, 6..24) > 200, "no title drawn");
        // Each series is drawn in its colour.
        for color in [panel::STATE, panel::COMMAND, panel::TARGET] {
            assert!(
                count(&p.image, [color.0, color.1, color.2]) > 500,
                "{color:?}"
            );
        }
        // The frames are shown in order; the padded one is not.
        let at = |s: u32| p.image.get_pixel(10 + s * 112 + 50, 56 + 50).0;
        assert_eq!(at(0), [200, 30, 30]);
        assert_ne!(at(1), [30, 200, 30]);
        assert_eq!(at(2), [30, 30, 200]);
        assert_eq!(at(3), [200, 200, 30]);
    }

    #[test]
    fn a_window_without_frames_has_no_frame_row() {
        let (mut w, spec) = window(0);
        w.images.clear();
        let p = window_picture(&w, &spec, "no frames").unwrap();
        assert_eq!(p.image.height(), 56 + 130 + 34 + 5 * 170);
        assert_eq!(p.panels.len(), 2 + JOINT_COUNT);
    }

    #[test]
    fn a_window_taken_under_another_spec_is_refused_not_drawn() {
        let (w, spec) = window(0);
        let quaternions = WindowSpec {
            orientation: OrientationRep::Quaternion,
            ..spec.clone()
        };
        let e = window_picture(&w, &quaternions, "x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("orientation"), "{e}");
        let longer = WindowSpec {
            history: 60,
            ..spec.clone()
        };
        assert!(window_picture(&w, &longer, "x").is_err());
        assert!(sample_picture(&w, &spec, &[0.0; 7], false, "x").is_err());
    }

    #[test]
    fn a_sample_picture_overlays_every_sample_and_names_them() {
        let (w, spec) = window(0);
        let samples: Vec<f32> = (0..3)
            .flat_map(|s| w.target.iter().map(move |v| v + 0.05 * s as f32))
            .collect();
        let p = sample_picture(&w, &spec, &samples, false, "three samples").unwrap();
        assert_eq!(p.panels, CANONICAL_JOINTS.map(String::from));
        assert_eq!(
            p.legend,
            [
                "joint state",
                "joint command",
                "recorded future",
                "3 sampled futures"
            ]
        );
        assert_eq!(p.image.dimensions(), (1200, 56 + 5 * 170));
        let drawn = p
            .image
            .pixels()
            .filter(|px| {
                let [r, g, b] = px.0;
                r > g && b > g && r < 250 && g > 40
            })
            .count();
        assert!(drawn > 500, "no sample lines ({drawn} pixels)");
        let one = sample_picture(&w, &spec, &samples[..10 * JOINT_COUNT], true, "one").unwrap();
        assert_eq!(one.legend[3], "one-step sample (distilled model)");
    }

    #[test]
    fn the_loss_svg_has_both_curves_the_learning_rate_and_a_log_axis_when_it_helps() {
        let curves = |fall: f64| Curves {
            train: (0..50)
                .map(|s| (s as f64, fall.powf(-(s as f64) / 50.0)))
                .collect(),
            validation: (0..5)
                .map(|s| (s as f64 * 10.0, 1.1 * fall.powf(-(s as f64) / 5.0)))
                .collect(),
            learning_rate: (0..50)
                .map(|s| (s as f64, 1e-4 * (1.0 - s as f64 / 50.0)))
                .collect(),
        };
        // The texts of an SVG's <text> elements.
        let texts = |svg: &str| -> Vec<String> {
            svg.split("<text")
                .skip(1)
                .filter_map(|t| Some(t[t.find('>')? + 1..t.find("</text>")?].trim().to_string()))
                .collect()
        };
        let svg = loss_svg(&curves(100.0), "denoising loss").unwrap();
        let shown = texts(&svg);
        for text in [
            "denoising loss",
            "train",
            "validation",
            "learning rate",
            "loss (log scale)",
            "step",
        ] {
            assert!(
                shown.iter().any(|t| t == text),
                "{text} missing from {shown:?}"
            );
        }
        assert!(svg.matches("<polyline").count() >= 3, "three lines");
        let flat = texts(&loss_svg(&curves(2.0), "flat").unwrap());
        assert!(flat.iter().any(|t| t == "loss"), "{flat:?}");
        let empty = loss_svg(&Curves::default(), "nothing").unwrap();
        assert!(empty.contains("no loss recorded yet"));
    }
}
