//! Sampled futures against the recorded one, per joint: the history, the recorded future
//! and every sample overlaid, so the spread of a diffusion policy's futures shows.

use super::panel::{self, history_time, target_time, Line, COMMAND, RECORDED, SAMPLED, STATE};
use super::{font, Picture, PictureError};
use crate::joints::{CANONICAL_JOINTS, JOINT_COUNT};
use crate::window::{Window, WindowSpec};

const WIDTH: u32 = 1200;
const COLS: usize = 4;
const PANEL_H: u32 = 170;

/// Draws the window's history, its recorded target and `samples` (each `target x 20`,
/// concatenated) under `title`. Only the newest history is shown, twice the target's span
/// but at least half a second, so that the future is wide enough to tell samples apart.
/// `distilled` names the samples one-step samples of a distilled model.
pub fn sample_picture(
    w: &Window,
    spec: &WindowSpec,
    samples: &[f32],
    distilled: bool,
    title: &str,
) -> Result<Picture, PictureError> {
    font()?;
    panel::check(w, spec)?;
    let (h, f) = (spec.history, spec.target);
    let per = f * JOINT_COUNT;
    if per == 0 || !samples.len().is_multiple_of(per) {
        return Err(PictureError(format!(
            "{} sample values are not whole {f}-step trajectories",
            samples.len()
        )));
    }
    let count = samples.len() / per;
    let shown = (2 * f).max(25).min(h);
    let first = (h - shown).max(w.pad.iter().position(|p| !p).unwrap_or(h));
    let x = panel::time_axis(h - shown, h, f);
    let pad_until = (first > h - shown).then(|| history_time(first, h));
    let sampled = match (distilled, count) {
        (true, 1) => "one-step sample (distilled model)".to_string(),
        (true, n) => format!("{n} one-step samples (distilled model)"),
        (false, 1) => "sampled future".to_string(),
        (false, n) => format!("{n} sampled futures"),
    };
    let legend = [
        ("joint state", STATE),
        ("joint command", COMMAND),
        ("recorded future", RECORDED),
        (sampled.as_str(), SAMPLED),
    ];
    let rows = JOINT_COUNT.div_ceil(COLS) as u32;
    let mut panels = Vec::new();
    let image = panel::canvas(WIDTH, rows * PANEL_H, title, &legend, |grid| {
        // Many samples over each other: each faint, where they agree the colour deepens.
        let alpha = (2.0 / count.max(1) as f64).clamp(0.25, 1.0);
        for (j, area) in grid.split_evenly((rows as usize, COLS)).iter().enumerate() {
            let Some(name) = CANONICAL_JOINTS.get(j) else {
                break;
            };
            let at = |v: &[f32], t: usize| v[t * JOINT_COUNT + j] as f64;
            let history = |v: &[f32]| (first..h).map(|t| (history_time(t, h), at(v, t))).collect();
            let from_now = |v: &[f32]| {
                (h.saturating_sub(1).max(first)..h)
                    .map(|t| (history_time(t, h), at(&w.joint_command_history, t)))
                    .chain((0..f).map(|k| (target_time(k), at(v, k))))
                    .collect()
            };
            let mut lines: Vec<Line> = samples
                .chunks_exact(per)
                .map(|s| Line {
                    alpha,
                    width: 1,
                    ..Line::new(SAMPLED, from_now(s))
                })
                .collect();
            lines.push(Line {
                width: 3,
                ..Line::new(COMMAND, history(&w.joint_command_history))
            });
            lines.push(Line::new(STATE, history(&w.joint_state)));
            lines.push(Line::new(RECORDED, from_now(&w.target)));
            panel::panel(area, name, x.clone(), "rad", &lines, pad_until)?;
            panels.push(name.to_string());
        }
        Ok(())
    })?;
    Ok(Picture {
        image,
        panels,
        legend: legend.iter().map(|(n, _)| n.to_string()).collect(),
    })
}
