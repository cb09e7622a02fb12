//! What the window and sample pictures share: a titled panel of lines against seconds with
//! "now" marked and padding shaded, a legend row, the palette, the time of a tick.

use std::ops::Range;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::typeset::Typeset;
use super::{Drawn, PictureError, FONT, FONT_DATA};
use crate::joints::JOINT_COUNT;
use crate::recording::{GameState, TICK_HZ};
use crate::window::{Window, WindowSpec};

pub(super) type Area<'a> = DrawingArea<Typeset<BitMapBackend<'a>>, Shift>;

pub(super) const STATE: RGBColor = RGBColor(31, 119, 180);
pub(super) const COMMAND: RGBColor = RGBColor(255, 127, 14);
pub(super) const TARGET: RGBColor = RGBColor(214, 39, 40);
pub(super) const RECORDED: RGBColor = RGBColor(0, 0, 0);
pub(super) const SAMPLED: RGBColor = RGBColor(148, 103, 189);
const PAD: RGBColor = RGBColor(236, 236, 236);
const NOW: RGBColor = RGBColor(120, 120, 120);
const TEXT: RGBColor = RGBColor(40, 40, 40);

/// A game state's colour, in every picture and in the HTML report (`tools::report`).
pub fn game_state_rgb(g: GameState) -> [u8; 3] {
    match g {
        GameState::Playing => [44, 160, 44],
        GameState::Positioning => [31, 119, 180],
        GameState::Stopped => [214, 39, 40],
        GameState::Unknown => [127, 127, 127],
    }
}

pub(super) fn game_state_color(g: GameState) -> RGBColor {
    let [r, gr, b] = game_state_rgb(g);
    RGBColor(r, gr, b)
}

/// Seconds from "now" of history step `t` of `h` (the newest is one tick before now).
pub(super) fn history_time(t: usize, h: usize) -> f64 {
    (t as f64 - h as f64) / TICK_HZ
}

/// Seconds from "now" of target step `k` (the first is now).
pub(super) fn target_time(k: usize) -> f64 {
    k as f64 / TICK_HZ
}

/// Refuses a window whose arrays do not have the lengths `spec` gives (a window taken
/// under another spec): the pictures index them by those lengths.
pub(super) fn check(w: &Window, spec: &WindowSpec) -> Result<(), PictureError> {
    let (h, f) = (spec.history, spec.target);
    let lengths = [
        ("joint states", w.joint_state.len(), h * JOINT_COUNT),
        ("commands", w.joint_command_history.len(), h * JOINT_COUNT),
        (
            "orientation",
            w.orientation.len(),
            h * spec.orientation.dims(),
        ),
        ("padding mask", w.pad.len(), h),
        ("target", w.target.len(), f * JOINT_COUNT),
    ];
    match lengths.iter().find(|(_, got, want)| got != want) {
        Some((what, got, want)) => Err(PictureError(format!(
            "the window's {what} hold {got} values, its spec says {want}"
        ))),
        None => Ok(()),
    }
}

/// The seconds a panel spans: from history step `from` of `h` to one tick past the last of
/// `f` target steps.
pub(super) fn time_axis(from: usize, h: usize, f: usize) -> Range<f64> {
    history_time(from, h)..target_time(f)
}

/// One series: (seconds, value) points in a colour; `alpha` below 1 for the many lines of
/// samples drawn over each other.
pub(super) struct Line {
    pub color: RGBColor,
    pub alpha: f64,
    pub width: u32,
    pub points: Vec<(f64, f64)>,
}

impl Line {
    pub fn new(color: RGBColor, points: Vec<(f64, f64)>) -> Line {
        Line {
            color,
            alpha: 1.0,
            width: 2,
            points,
        }
    }
}

/// The value axis's range over every finite point, with a margin (and a minimum span, so
/// a joint that does not move is not drawn as noise).
fn value_range(lines: &[Line]) -> Range<f64> {
    let (lo, hi) = lines
        .iter()
        .flat_map(|l| l.points.iter().map(|p| p.1))
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return -1.0..1.0;
    }
    let span = (hi - lo).max(0.05);
    let mid = (lo + hi) / 2.0;
    mid - span * 0.56..mid + span * 0.56
}

/// Draws `lines` in `area` under `title`, seconds on `x` ("now" at 0), `unit` on the value
/// axis; the padded history (before `pad_until` seconds) shaded and labelled.
pub(super) fn panel(
    area: &Area,
    title: &str,
    x: Range<f64>,
    unit: &str,
    lines: &[Line],
    pad_until: Option<f64>,
) -> Result<(), PictureError> {
    let y = value_range(lines);
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, 15).into_font().color(&TEXT))
        .margin(4)
        .margin_right(12)
        .x_label_area_size(18)
        .y_label_area_size(46)
        .build_cartesian_2d(x.clone(), y.clone())
        .drawn()?;
    chart
        .configure_mesh()
        .x_labels(6)
        .y_labels(4)
        .x_label_formatter(&|v| match v.abs() < 1e-9 {
            true => "now".to_string(),
            false => format!("{v:.1} s"),
        })
        // Not "-0.00" for a label a rounding below zero.
        .y_label_formatter(&|v| format!("{:.2}", if v.abs() < 0.005 { 0.0 } else { *v }))
        .y_desc(unit)
        .label_style((FONT, 11).into_font().color(&TEXT))
        .axis_desc_style((FONT, 11).into_font().color(&TEXT))
        .light_line_style(RGBColor(246, 246, 246))
        .bold_line_style(RGBColor(226, 226, 226))
        .draw()
        .drawn()?;
    if let Some(until) = pad_until.filter(|&p| p > x.start) {
        let until = until.min(x.end);
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(x.start, y.start), (until, y.end)],
                PAD.filled(),
            )))
            .drawn()?;
        chart
            .draw_series(std::iter::once(Text::new(
                "padding",
                (x.start, y.end),
                (FONT, 11).into_font().color(&NOW),
            )))
            .drawn()?;
    }
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(0.0, y.start), (0.0, y.end)],
            NOW.stroke_width(1),
        )))
        .drawn()?;
    for line in lines {
        let style = line.color.mix(line.alpha).stroke_width(line.width);
        chart
            .draw_series(LineSeries::new(line.points.iter().copied(), style))
            .drawn()?;
    }
    Ok(())
}

/// A row of legend entries (a short line in the series' colour, then its name) from `at`.
pub(super) fn legend(
    area: &Area,
    at: (i32, i32),
    entries: &[(&str, RGBColor)],
) -> Result<(), PictureError> {
    let style = (FONT, 14).into_font().color(&TEXT);
    let (mut x, y) = at;
    for (name, color) in entries {
        area.draw(&PathElement::new(
            vec![(x, y + 8), (x + 26, y + 8)],
            color.stroke_width(3),
        ))
        .drawn()?;
        area.draw_text(name, &style, (x + 32, y)).drawn()?;
        let (w, _) = area.estimate_text_size(name, &style).drawn()?;
        x += 32 + w as i32 + 24;
    }
    Ok(())
}

/// A picture `width` wide: the title and the legend in a header `HEADER` high, then `body`
/// drawn into the `height` below it.
pub(super) fn canvas(
    width: u32,
    height: u32,
    title: &str,
    entries: &[(&str, RGBColor)],
    body: impl FnOnce(&Area) -> Result<(), PictureError>,
) -> Result<image::RgbImage, PictureError> {
    let full = HEADER + height;
    let mut buf = vec![255u8; (width * full * 3) as usize];
    {
        let backend = BitMapBackend::with_buffer(&mut buf, (width, full));
        let root = Typeset::new(backend, FONT_DATA)?.into_drawing_area();
        root.fill(&WHITE).drawn()?;
        let (head, rest) = root.split_vertically(HEADER);
        text(&head, title, 18, (12, 6))?;
        legend(&head, (12, 32), entries)?;
        body(&rest)?;
        root.present().drawn()?;
    }
    image::RgbImage::from_raw(width, full, buf)
        .ok_or_else(|| PictureError("the drawing buffer has the wrong size".into()))
}

/// Pixels above a [`canvas`]'s body: its title and legend.
pub(super) const HEADER: u32 = 56;

/// A line of text at `at` in `size` points.
pub(super) fn text(area: &Area, s: &str, size: u32, at: (i32, i32)) -> Result<(), PictureError> {
    area.draw_text(s, &(FONT, size).into_font().color(&TEXT), at)
        .drawn()
}
