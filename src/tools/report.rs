//! The HTML statistics report: one self-contained file, plots as inline SVG.

use std::fmt::Write;

use super::stats::{fresh_ticks, Stats, Table};
use crate::joints::{CANONICAL_JOINTS, JOINT_COUNT};
use crate::recording::GameState;
use crate::still::{still_mask, StillRule};
use crate::store::Dataset;

const STATES: [GameState; 4] = [
    GameState::Playing,
    GameState::Positioning,
    GameState::Stopped,
    GameState::Unknown,
];

/// A game state's colour, the pictures' ([`crate::picture::game_state_rgb`]), as CSS.
fn color(g: GameState) -> String {
    let [r, gr, b] = crate::picture::game_state_rgb(g);
    format!("#{r:02x}{gr:02x}{b:02x}")
}

/// The game states' legend: a swatch and a name each, from `x` along `y`.
fn state_legend(s: &mut String, x: usize, y: usize) {
    for (k, g) in STATES.iter().enumerate() {
        let _ = write!(s, "<rect x=\"{}\" y=\"{y}\" width=\"12\" height=\"12\" fill=\"{}\"/><text x=\"{}\" y=\"{}\" font-size=\"12\">{}</text>", x + k * 130, color(*g), x + 16 + k * 130, y + 11, g.as_str());
    }
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Horizontal bars: one per (label, value), scaled to the largest.
fn bars(title: &str, rows: &[(String, f64)], unit: &str, color: &str) -> String {
    let h = 22 * rows.len().max(1) + 40;
    let max = rows.iter().map(|r| r.1).fold(0.0, f64::max).max(1e-9);
    let mut s = format!(
        "<figure><figcaption>{}</figcaption><svg width=\"760\" height=\"{h}\" role=\"img\">",
        esc(title)
    );
    for (i, (label, v)) in rows.iter().enumerate() {
        let y = 20 + i * 22;
        let w = 440.0 * v / max;
        let _ = write!(
            s,
            "<text x=\"210\" y=\"{}\" text-anchor=\"end\" font-size=\"12\">{}</text><rect x=\"220\" y=\"{y}\" width=\"{w:.1}\" height=\"16\" fill=\"{color}\"/><text x=\"{:.1}\" y=\"{}\" font-size=\"12\">{v:.2} {unit}</text>",
            y + 12,
            esc(label),
            225.0 + w,
            y + 12
        );
    }
    s.push_str("</svg></figure>");
    s
}

fn histograms(ds: &Dataset) -> String {
    let mut s = String::from("<figure><figcaption>Joint angle distributions (joint states, radians)</figcaption><div class=\"grid\">");
    for j in 0..JOINT_COUNT {
        let values: Vec<f64> = ds
            .recordings()
            .iter()
            .flat_map(|r| r.ticks.joint_state.iter().map(move |row| row[j]))
            .collect();
        let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let bins = 30;
        let mut counts = vec![0usize; bins];
        if hi > lo {
            for v in &values {
                let b = (((v - lo) / (hi - lo)) * bins as f64) as usize;
                counts[b.min(bins - 1)] += 1;
            }
        } else if !values.is_empty() {
            counts[0] = values.len();
        }
        let top = counts.iter().copied().max().unwrap_or(1).max(1) as f64;
        let _ = write!(s, "<svg width=\"180\" height=\"110\" role=\"img\"><text x=\"90\" y=\"12\" text-anchor=\"middle\" font-size=\"11\">{}</text>", CANONICAL_JOINTS[j]);
        for (b, c) in counts.iter().enumerate() {
            let bh = 70.0 * *c as f64 / top;
            let _ = write!(
                s,
                "<rect x=\"{}\" y=\"{:.1}\" width=\"5\" height=\"{bh:.1}\" fill=\"#1f77b4\"/>",
                5 + b * 5 + b / 3,
                88.0 - bh
            );
        }
        let (lo, hi) = if values.is_empty() {
            (0.0, 0.0)
        } else {
            (lo, hi)
        };
        let _ = write!(s, "<text x=\"5\" y=\"104\" font-size=\"10\">{lo:.2}</text><text x=\"175\" y=\"104\" text-anchor=\"end\" font-size=\"10\">{hi:.2}</text></svg>");
    }
    s.push_str("</div></figure>");
    s
}

fn game_states(stats: &Stats) -> String {
    let mut rows: Vec<(String, Vec<u64>)> = stats
        .recordings
        .iter()
        .map(|r| {
            (
                r.name.clone(),
                STATES
                    .iter()
                    .map(|g| r.game_state_ticks.get(g.as_str()).copied().unwrap_or(0))
                    .collect(),
            )
        })
        .collect();
    let total: Vec<u64> = (0..4).map(|i| rows.iter().map(|r| r.1[i]).sum()).collect();
    rows.insert(0, ("all recordings".into(), total));
    let h = 22 * rows.len() + 50;
    let mut s = format!("<figure><figcaption>Game-state shares (of ticks)</figcaption><svg width=\"760\" height=\"{h}\" role=\"img\">");
    for (i, (label, counts)) in rows.iter().enumerate() {
        let y = 20 + i * 22;
        let sum = counts.iter().sum::<u64>().max(1) as f64;
        let mut x = 220.0;
        let _ = write!(
            s,
            "<text x=\"210\" y=\"{}\" text-anchor=\"end\" font-size=\"12\">{}</text>",
            y + 12,
            esc(label)
        );
        for (k, c) in counts.iter().enumerate() {
            let w = 500.0 * *c as f64 / sum;
            let _ = write!(s, "<rect x=\"{x:.1}\" y=\"{y}\" width=\"{w:.1}\" height=\"16\" fill=\"{}\"><title>{} {:.1}%</title></rect>", color(STATES[k]), STATES[k].as_str(), 100.0 * *c as f64 / sum);
            x += w;
        }
    }
    state_legend(&mut s, 220, 20 + rows.len() * 22 + 8);
    s.push_str("</svg></figure>");
    s
}

/// Columns of a timeline row (one recording's whole length, whatever it is).
const BINS: usize = 520;

/// Per recording, along its whole length: the game state, the standing-still spans and the
/// ticks with a fresh camera frame, each binned into [`BINS`] columns and drawn as runs.
fn timelines(ds: &Dataset) -> String {
    let rule = StillRule::default();
    let lane = |s: &mut String,
                y: usize,
                label: &str,
                runs: Vec<(usize, usize, String, String)>| {
        let _ = write!(
            s,
            "<text x=\"222\" y=\"{}\" text-anchor=\"end\" font-size=\"10\" fill=\"#666\">{label}</text>",
            y + 9
        );
        for (from, to, color, tip) in runs {
            let _ = write!(
                s,
                "<rect x=\"{}\" y=\"{y}\" width=\"{}\" height=\"10\" fill=\"{color}\"><title>{tip}</title></rect>",
                230 + from,
                to - from
            );
        }
    };
    let rows = ds.recordings().len();
    let mut s = format!(
        "<figure><figcaption>Timelines: game state, standing still, frame coverage (each recording along its own length)</figcaption><svg width=\"820\" height=\"{}\" role=\"img\">",
        rows * 64 + 30
    );
    for (i, r) in ds.recordings().iter().enumerate() {
        let n = r.ticks.len();
        let y = 8 + i * 64;
        let minutes = n as f64 / crate::recording::TICK_HZ / 60.0;
        let _ = write!(
            s,
            "<text x=\"0\" y=\"{}\" font-size=\"12\">{}</text><text x=\"{}\" y=\"{}\" font-size=\"10\" fill=\"#666\">{minutes:.1} min</text>",
            y + 24,
            esc(&r.meta.name),
            234 + BINS,
            y + 24
        );
        let bin = |b: usize| (b * n / BINS)..((b + 1) * n / BINS).max(b * n / BINS + 1).min(n);
        let span = |from: usize, to: usize| {
            let m = |b: usize| b as f64 * minutes / BINS as f64;
            format!("{:.2}-{:.2} min", m(from), m(to))
        };
        // Runs of equal bins, coloured by `color` (None: not drawn).
        let runs = |value: &dyn Fn(usize) -> Option<(String, String)>| {
            let mut out = Vec::new();
            let mut b = 0;
            while n > 0 && b < BINS {
                let v = value(b);
                let mut e = b + 1;
                while e < BINS && value(e) == v {
                    e += 1;
                }
                if let Some((color, what)) = v {
                    out.push((b, e, color, format!("{what} {}", span(b, e))));
                }
                b = e;
            }
            out
        };
        let game = |b: usize| {
            let ticks = &r.ticks.game_state[bin(b)];
            let count = |g: &GameState| ticks.iter().filter(|t| *t == g).count();
            let g = STATES
                .iter()
                .max_by_key(|g| count(g))
                .unwrap_or(&GameState::Unknown);
            Some((color(*g), g.as_str().to_string()))
        };
        let share = |mask: &[bool], b: usize| {
            let range = bin(b);
            let len = range.len().max(1);
            mask[range].iter().filter(|v| **v).count() * 2 > len
        };
        let still = still_mask(&r.ticks.joint_command, &rule);
        let fresh = fresh_ticks(r);
        lane(&mut s, y + 4, "game state", runs(&game));
        lane(
            &mut s,
            y + 18,
            "standing still",
            runs(&|b| share(&still, b).then(|| ("#ff7f0e".into(), "standing still".into()))),
        );
        lane(
            &mut s,
            y + 32,
            "frames",
            runs(&|b| match share(&fresh, b) {
                true => Some(("#2ca02c".into(), "fresh frames".into())),
                false => Some(("#eeeeee".into(), "no fresh frame".into())),
            }),
        );
    }
    state_legend(&mut s, 230, rows * 64 + 12);
    s.push_str("</svg></figure>");
    s
}

fn table_html(title: &str, t: &Table) -> String {
    let d = &t.duration_minutes;
    let s = &t.samples;
    format!(
        "<tr><th>{}</th><td>{}</td><td>{:.2}</td><td>{:.2} ± {:.2}</td><td>{:.2}</td><td>{:.2}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
        esc(title), t.recordings, d.min, d.mean, d.sd, d.max, d.total, s.image, s.rotation, s.joint_state, s.joint_command, s.game_state, s.total
    )
}

/// The report for `ds` as one HTML document.
pub fn html_report(ds: &Dataset, stats: &Stats) -> String {
    let mut rows = table_html("dataset", &stats.dataset);
    for (k, t) in &stats.by_team {
        rows.push_str(&table_html(&format!("team {k}"), t));
    }
    for (k, t) in &stats.by_event {
        rows.push_str(&table_html(&format!("event {k}"), t));
    }
    let durations: Vec<(String, f64)> = stats
        .recordings
        .iter()
        .map(|r| (r.name.clone(), r.minutes))
        .collect();
    let still: Vec<(String, f64)> = stats
        .recordings
        .iter()
        .map(|r| (r.name.clone(), 100.0 * r.still_share))
        .collect();
    let fresh: Vec<(String, f64)> = stats
        .recordings
        .iter()
        .map(|r| (r.name.clone(), 100.0 * r.frames.fresh_share))
        .collect();
    let fresh_title = format!(
        "Frame coverage (ticks whose newest camera frame is at most {} ms old)",
        super::stats::FRESH_NS / 1_000_000
    );
    format!(
        "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>soccerdata: {title}</title><style>\
body{{font-family:sans-serif;margin:24px;color:#222}}table{{border-collapse:collapse;font-size:13px}}\
td,th{{border:1px solid #ccc;padding:4px 8px;text-align:right}}th{{text-align:left;background:#f4f4f4}}\
figure{{margin:24px 0}}figcaption{{font-weight:bold;margin-bottom:6px}}.grid{{display:grid;grid-template-columns:repeat(5,180px);gap:6px}}\
</style></head><body><h1>Dataset {title}</h1><p>{n} recordings, {total:.1} minutes at 50 Hz.</p>\
<table><tr><th></th><th>recordings</th><th>min [min]</th><th>mean ± SD [min]</th><th>max [min]</th><th>total [min]</th>\
<th>image</th><th>rotation</th><th>joint state</th><th>joint command</th><th>game state</th><th>total samples</th></tr>{rows}</table>\
{durations}{hist}{games}{timelines}{still}{fresh}</body></html>",
        title = esc(&ds.path().display().to_string()),
        n = stats.dataset.recordings,
        total = stats.dataset.duration_minutes.total,
        durations = bars("Recording durations", &durations, "min", "#1f77b4"),
        hist = histograms(ds),
        games = game_states(stats),
        timelines = timelines(ds),
        still = bars("Standing still (windows whose commands move < 0.01 rad)", &still, "%", "#ff7f0e"),
        fresh = bars(&fresh_title, &fresh, "%", "#2ca02c"),
    )
}
