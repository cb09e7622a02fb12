//! The loss curve as a standalone SVG (log-scaled loss against step).

use super::checkpoint::LossPoint;

/// A named, coloured line of (step, loss) points.
type Series<'a> = (&'a str, &'a str, Vec<(f64, f64)>);

/// Train and validation loss against step; `title` heads the plot.
pub fn svg(points: &[LossPoint], title: &str) -> String {
    let (w, h, m) = (640.0, 360.0, 48.0);
    let series: [Series; 2] = [
        (
            "train",
            "#1f77b4",
            points.iter().map(|p| (p.step as f64, p.train)).collect(),
        ),
        (
            "validation",
            "#d62728",
            points
                .iter()
                .filter_map(|p| p.validation.map(|v| (p.step as f64, v)))
                .collect(),
        ),
    ];
    let finite = |v: f64| v.is_finite() && v > 0.0;
    let all: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.2.iter().copied())
        .filter(|p| finite(p.1))
        .collect();
    let mut out = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n<text x=\"{m}\" y=\"20\" font-size=\"14\">{}</text>\n",
        title.replace('&', "&amp;").replace('<', "&lt;")
    );
    if all.is_empty() {
        out.push_str("<text x=\"50%\" y=\"50%\">no loss recorded yet</text>\n</svg>\n");
        return out;
    }
    let x_max = all.iter().map(|p| p.0).fold(1.0, f64::max);
    let y_lo = all
        .iter()
        .map(|p| p.1.log10())
        .fold(f64::INFINITY, f64::min)
        .floor();
    let y_hi = all
        .iter()
        .map(|p| p.1.log10())
        .fold(f64::NEG_INFINITY, f64::max)
        .ceil();
    let y_hi = if y_hi <= y_lo { y_lo + 1.0 } else { y_hi };
    let px = |x: f64| m + x / x_max * (w - 2.0 * m);
    let py = |y: f64| h - m - (y.log10() - y_lo) / (y_hi - y_lo) * (h - 2.0 * m);
    out.push_str(&format!(
        "<line x1=\"{m}\" y1=\"{0}\" x2=\"{1}\" y2=\"{0}\" stroke=\"black\"/>\n<line x1=\"{m}\" y1=\"{m}\" x2=\"{m}\" y2=\"{0}\" stroke=\"black\"/>\n<text x=\"{1}\" y=\"{2}\" text-anchor=\"end\">step {x_max}</text>\n",
        h - m,
        w - m,
        h - m + 16.0
    ));
    for e in y_lo as i32..=y_hi as i32 {
        let y = py(10f64.powi(e));
        out.push_str(&format!(
            "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">1e{e}</text>\n",
            m - 4.0,
            y + 4.0
        ));
    }
    for (i, (name, color, pts)) in series.iter().enumerate() {
        let path: Vec<String> = pts
            .iter()
            .filter(|p| finite(p.1))
            .map(|&(x, y)| format!("{:.1},{:.1}", px(x), py(y)))
            .collect();
        if !path.is_empty() {
            out.push_str(&format!(
                "<polyline fill=\"none\" stroke=\"{color}\" stroke-width=\"1.5\" points=\"{}\"/>\n",
                path.join(" ")
            ));
        }
        out.push_str(&format!(
            "<text x=\"{}\" y=\"{}\" fill=\"{color}\">{name}</text>\n",
            w - m - 80.0,
            m + 16.0 * i as f64
        ));
    }
    out.push_str("</svg>\n");
    out
}
