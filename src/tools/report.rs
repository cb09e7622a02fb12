//! The HTML statistics report: one self-contained file, plots as inline SVG.

use std::fmt::Write;

use super::stats::{Stats, Table};
use crate::joints::{CANONICAL_JOINTS, JOINT_COUNT};
use crate::store::Dataset;

const COLORS: [&str; 4] = ["#2ca02c", "#1f77b4", "#d62728", "#7f7f7f"];
const STATES: [&str; 4] = ["PLAYING", "POSITIONING", "STOPPED", "UNKNOWN"];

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
                    .map(|k| r.game_state_ticks.get(*k).copied().unwrap_or(0))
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
            let _ = write!(s, "<rect x=\"{x:.1}\" y=\"{y}\" width=\"{w:.1}\" height=\"16\" fill=\"{}\"><title>{} {:.1}%</title></rect>", COLORS[k], STATES[k], 100.0 * *c as f64 / sum);
            x += w;
        }
    }
    let y = 20 + rows.len() * 22 + 8;
    for (k, name) in STATES.iter().enumerate() {
        let _ = write!(s, "<rect x=\"{}\" y=\"{y}\" width=\"12\" height=\"12\" fill=\"{}\"/><text x=\"{}\" y=\"{}\" font-size=\"12\">{name}</text>", 220 + k * 130, COLORS[k], 236 + k * 130, y + 11);
    }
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
{durations}{hist}{games}{still}{fresh}</body></html>",
        title = esc(&ds.path().display().to_string()),
        n = stats.dataset.recordings,
        total = stats.dataset.duration_minutes.total,
        durations = bars("Recording durations", &durations, "min", "#1f77b4"),
        hist = histograms(ds),
        games = game_states(stats),
        still = bars("Standing still (windows whose commands move < 0.01 rad)", &still, "%", "#ff7f0e"),
        fresh = bars(&fresh_title, &fresh, "%", "#2ca02c"),
    )
}
