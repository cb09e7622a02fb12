//! A window the way a person checks it: the frames along the top with their times, the
//! orientation and the game state as strips, then one panel per joint in the canonical
//! order, history (states and commands) and the target future on one time axis.

use plotters::prelude::*;

use super::panel::{self, history_time, target_time, Line, COMMAND, HEADER, STATE, TARGET};
use super::{font, Drawn, Picture, PictureError};
use crate::joints::{CANONICAL_JOINTS, JOINT_COUNT};
use crate::window::{OrientationRep, Window, WindowSpec};

const WIDTH: u32 = 1200;
const THUMB: u32 = 112;
const STRIP: u32 = 130;
const GAME: u32 = 34;
const COLS: usize = 4;
const PANEL_H: u32 = 170;

/// The orientation's components as the window carries them.
fn components(rep: OrientationRep) -> (&'static [&'static str], &'static str) {
    match rep {
        OrientationRep::Quaternion => (&["x", "y", "z", "w"], ""),
        OrientationRep::AxisAngle => (&["x", "y", "z"], "rad"),
        OrientationRep::RollPitch => (&["roll", "pitch"], "rad"),
        OrientationRep::FiveD => (&["axis x", "axis y", "axis z", "sin", "cos"], ""),
    }
}

const COMPONENT_COLORS: [RGBColor; 5] = [
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// Draws `w` (taken under `spec`) under `title`. Roll and pitch read best: take the window
/// with [`OrientationRep::RollPitch`] for a picture; other forms are drawn as their parts.
pub fn window_picture(w: &Window, spec: &WindowSpec, title: &str) -> Result<Picture, PictureError> {
    font()?;
    panel::check(w, spec)?;
    let (h, f) = (spec.history, spec.target);
    let frames = (!w.images.is_empty()).then_some(w.image_times_ns.len());
    let thumb = frames.map_or(0, |k| THUMB.min((WIDTH - 20) / k.max(1) as u32));
    let frames_h = frames.map_or(0, |_| thumb + 24);
    let rows = JOINT_COUNT.div_ceil(COLS) as u32;
    let x = panel::time_axis(0, h, f);
    let first_real = w.pad.iter().position(|p| !p).unwrap_or(h);
    let pad_until = (first_real > 0).then(|| history_time(first_real, h));
    let legend = [
        ("joint state", STATE),
        ("joint command", COMMAND),
        ("target (the recorded future)", TARGET),
    ];
    let mut panels = Vec::new();
    let height = frames_h + STRIP + GAME + rows * PANEL_H;
    let mut image = panel::canvas(WIDTH, height, title, &legend, |body| {
        let (top, rest) = body.split_vertically(frames_h);
        if frames.is_some() {
            for (s, time) in w.image_times_ns.iter().enumerate() {
                let x0 = 10 + (s as u32 * thumb) as i32;
                let label = match time {
                    Some(t) => format!("{:+.2} s", (t - w.tick_time_ns) as f64 / 1e9),
                    None => {
                        top.draw(&Rectangle::new(
                            [(x0 + 1, 1), (x0 + thumb as i32 - 2, thumb as i32 - 2)],
                            RGBColor(236, 236, 236).filled(),
                        ))
                        .drawn()?;
                        "padding".to_string()
                    }
                };
                panel::text(&top, &label, 12, (x0 + 4, thumb as i32 + 4))?;
            }
        }
        let (strip, rest) = rest.split_vertically(STRIP);
        let (names, unit) = components(spec.orientation);
        let dims = names.len();
        let lines: Vec<Line> = (0..dims)
            .map(|d| {
                let points = (first_real..h)
                    .map(|t| (history_time(t, h), w.orientation[t * dims + d] as f64))
                    .collect();
                Line::new(COMPONENT_COLORS[d % COMPONENT_COLORS.len()], points)
            })
            .collect();
        let caption = format!("orientation: {}", names.join(", "));
        panel::panel(&strip, &caption, x.clone(), unit, &lines, pad_until)?;
        let (_, right) = strip.split_horizontally(WIDTH - 260);
        let entries: Vec<(&str, RGBColor)> = names
            .iter()
            .zip(COMPONENT_COLORS.iter().cycle())
            .map(|(n, c)| (*n, *c))
            .collect();
        panel::legend(&right, (0, 2), &entries)?;
        panels.push("orientation".to_string());
        let (game, grid) = rest.split_vertically(GAME);
        let state = w.game_state;
        game.draw(&Rectangle::new(
            [(58, 4), (WIDTH as i32 - 12, GAME as i32 - 6)],
            panel::game_state_color(state).mix(0.25).filled(),
        ))
        .drawn()?;
        panel::text(
            &game,
            &format!("game state: {}", state.as_str()),
            15,
            (66, 8),
        )?;
        panels.push("game state".to_string());
        for (j, area) in grid.split_evenly((rows as usize, COLS)).iter().enumerate() {
            let Some(name) = CANONICAL_JOINTS.get(j) else {
                break;
            };
            let series = |v: &[f32], t: usize| v[t * JOINT_COUNT + j] as f64;
            let states = (first_real..h).map(|t| (history_time(t, h), series(&w.joint_state, t)));
            let commands =
                (first_real..h).map(|t| (history_time(t, h), series(&w.joint_command_history, t)));
            // The target continues the command line from the newest history tick.
            let target = (h.saturating_sub(1).max(first_real)..h)
                .map(|t| (history_time(t, h), series(&w.joint_command_history, t)))
                .chain((0..f).map(|k| (target_time(k), series(&w.target, k))));
            // Commands broader, under the states: where they coincide both show.
            let lines = [
                Line {
                    width: 3,
                    ..Line::new(COMMAND, commands.collect())
                },
                Line::new(STATE, states.collect()),
                Line::new(TARGET, target.collect()),
            ];
            panel::panel(area, name, x.clone(), "rad", &lines, pad_until)?;
            panels.push(name.to_string());
        }
        Ok(())
    })?;
    if frames.is_some() {
        let side = spec.image_size;
        let px = (side * side * 3) as usize;
        for (s, time) in w.image_times_ns.iter().enumerate() {
            let Some(pixels) = w
                .images
                .get(s * px..(s + 1) * px)
                .filter(|_| time.is_some())
            else {
                continue;
            };
            let Some(frame) = image::RgbImage::from_raw(side, side, pixels.to_vec()) else {
                continue;
            };
            let small = image::imageops::thumbnail(&frame, thumb - 4, thumb - 4);
            let x0 = 10 + s as u32 * thumb + 2;
            image::imageops::replace(&mut image, &small, x0 as i64, (HEADER + 2) as i64);
        }
    }
    Ok(Picture {
        image,
        panels,
        legend: legend.iter().map(|(n, _)| n.to_string()).collect(),
    })
}
