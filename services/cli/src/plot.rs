//! SVG plots, written by hand to keep the command line free of a plotting stack.

use anyhow::{Context, Result};
use s2_engine::seqgen::CurvePoint;
use s2_proto::RunResult;
use std::fmt::Write;
use std::path::Path;

/// Most spikes drawn in one raster; beyond this the plot says it is truncated.
const MAX_DRAWN_SPIKES: usize = 200_000;

const PALETTE: [&str; 8] = ["#1f77b4", "#d62728", "#9467bd", "#2ca02c", "#ff7f0e", "#8c564b", "#e377c2", "#17becf"];

pub(crate) fn write(path: &Path, svg: &str) -> Result<()> {
    std::fs::write(path, svg).with_context(|| format!("writing {}", path.display()))
}

/// A spike raster: one band per population with spikes, neurons bottom to top, steps left to right.
pub(crate) fn raster(result: &RunResult) -> String {
    let shown: Vec<usize> =
        (0..result.populations.len()).filter(|&p| result.spikes().any(|s| s.population as usize == p)).collect();
    let sizes = &result.sizes;
    let steps = result.summary.steps.max(1) as f64;
    let (left, right, top, band, gap) = (110.0, 20.0, 40.0, 120.0, 18.0);
    let width = 960.0;
    let height = top + shown.len().max(1) as f64 * (band + gap) + 30.0;
    let plot_width = width - left - right;
    let mut svg = header(width, height);
    let total = result.spikes().count();
    let title = if total > MAX_DRAWN_SPIKES {
        format!("{} — first {MAX_DRAWN_SPIKES} of {total} spikes", result.job_name)
    } else {
        format!("{} — {total} spikes", result.job_name)
    };
    text(&mut svg, width / 2.0, 22.0, "middle", 15, &title);
    for (row, &p) in shown.iter().enumerate() {
        let y0 = top + row as f64 * (band + gap);
        let _ = write!(
            svg,
            r##"<rect x="{left}" y="{y0}" width="{plot_width}" height="{band}" fill="none" stroke="#999"/>"##
        );
        text(&mut svg, left - 8.0, y0 + band / 2.0, "end", 12, &result.populations[p]);
        text(&mut svg, left - 8.0, y0 + band - 6.0, "end", 9, "0");
        text(&mut svg, left - 8.0, y0 + 6.0, "end", 9, &(sizes[p] - 1).to_string());
        let color = PALETTE[row % PALETTE.len()];
        let rows = sizes[p].max(1) as f64;
        let tick = (band / rows).clamp(0.6, 6.0);
        let _ = write!(svg, r#"<g stroke="{color}" stroke-width="1.2">"#);
        for s in result.spikes().filter(|s| s.population as usize == p).take(MAX_DRAWN_SPIKES) {
            let x = left + (s.step as f64 + 0.5) / steps * plot_width;
            let y = y0 + band - (s.neuron as f64 + 0.5) / rows * band;
            let _ =
                write!(svg, r#"<line x1="{x:.1}" x2="{x:.1}" y1="{:.1}" y2="{:.1}"/>"#, y - tick / 2.0, y + tick / 2.0);
        }
        svg.push_str("</g>");
    }
    let axis_y = top + shown.len().max(1) as f64 * (band + gap) + 4.0;
    text(&mut svg, left, axis_y, "start", 11, "step 0");
    text(&mut svg, width - right, axis_y, "end", 11, &format!("step {}", result.summary.steps));
    svg.push_str("</svg>\n");
    svg
}

pub(crate) fn header(width: f64, height: f64) -> String {
    format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" viewBox="0 0 {width} {height}" font-family="sans-serif"><rect width="100%" height="100%" fill="white"/>"#
    )
}

pub(crate) fn text(svg: &mut String, x: f64, y: f64, anchor: &str, size: u32, content: &str) {
    let escaped = content.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;");
    let _ = write!(
        svg,
        r#"<text x="{x:.1}" y="{y:.1}" text-anchor="{anchor}" font-size="{size}" dominant-baseline="middle">{escaped}</text>"#
    );
}

/// Map plot coordinates: a square polar panel centred at (cx, cy) with radius `scale` for r = 1.
fn polyline(points: &[(f64, f64)], cx: f64, cy: f64, scale: f64, closed: bool) -> String {
    let mut path = String::new();
    for (k, &(phi, r)) in points.iter().enumerate() {
        let (x, y) = (cx + scale * r * phi.cos(), cy - scale * r * phi.sin());
        let _ = write!(path, "{}{x:.1},{y:.1} ", if k == 0 { "M" } else { "L" });
    }
    if closed && !points.is_empty() {
        path.push('Z');
    }
    path
}

/// A polar trajectory: `achieved` solid, `target` dashed; points are (phi, r) with r = 1 the
/// largest radius.
pub(crate) fn polar(title: &str, target: Option<&[(f64, f64)]>, achieved: &[(f64, f64)]) -> String {
    let (width, height) = (560.0, 600.0);
    let (cx, cy, scale) = (280.0, 320.0, 230.0);
    let mut svg = header(width, height);
    text(&mut svg, width / 2.0, 22.0, "middle", 15, title);
    for ring in [0.25, 0.5, 0.75, 1.0] {
        let _ = write!(svg, r##"<circle cx="{cx}" cy="{cy}" r="{:.1}" fill="none" stroke="#ddd"/>"##, scale * ring);
    }
    for k in 0..8 {
        let phi = std::f64::consts::TAU * k as f64 / 8.0;
        let _ = write!(
            svg,
            r##"<line x1="{cx}" y1="{cy}" x2="{:.1}" y2="{:.1}" stroke="#eee"/>"##,
            cx + scale * phi.cos(),
            cy - scale * phi.sin()
        );
    }
    text(&mut svg, cx + scale + 6.0, cy, "start", 10, "φ=0");
    if let Some(target) = target {
        let _ = write!(
            svg,
            r##"<path d="{}" fill="none" stroke="#555" stroke-width="2" stroke-dasharray="6 4"/>"##,
            polyline(target, cx, cy, scale, true)
        );
    }
    let _ = write!(
        svg,
        r##"<path d="{}" fill="none" stroke="#d62728" stroke-width="2"/>"##,
        polyline(achieved, cx, cy, scale, target.is_some())
    );
    let legend = if target.is_some() { "dashed: target   solid: achieved" } else { "achieved trajectory" };
    text(&mut svg, width / 2.0, height - 16.0, "middle", 11, legend);
    svg.push_str("</svg>\n");
    svg
}

/// Both tuning curves against the modulatory ISI, each on its own axis.
pub(crate) fn tuning_curves(curve: &[CurvePoint]) -> String {
    let (width, height) = (900.0, 420.0);
    let mut svg = header(width, height);
    text(&mut svg, width / 2.0, 22.0, "middle", 15, "sequence generator tuning curves");
    type Value = fn(&CurvePoint) -> Option<f64>;
    let panels: [(&str, Value); 2] = [
        ("dwell per node (steps) vs rotation ISI", |p| p.dwell),
        ("readout spikes per step vs readout ISI", |p| p.readout_rate),
    ];
    for (k, (label, value)) in panels.iter().enumerate() {
        let (x0, y0, w, h) = (60.0 + k as f64 * 440.0, 50.0, 380.0, 310.0);
        let points: Vec<(f64, f64)> = curve.iter().filter_map(|p| value(p).map(|v| (p.isi as f64, v))).collect();
        let (xmin, xmax) = (curve.first().map_or(0.0, |p| p.isi as f64), curve.last().map_or(1.0, |p| p.isi as f64));
        let ymax = points.iter().map(|p| p.1).fold(0.0, f64::max).max(1e-9) * 1.1;
        let _ = write!(svg, r##"<rect x="{x0}" y="{y0}" width="{w}" height="{h}" fill="none" stroke="#999"/>"##);
        text(&mut svg, x0 + w / 2.0, y0 - 12.0, "middle", 12, label);
        text(&mut svg, x0, y0 + h + 14.0, "start", 10, &format!("ISI {xmin}"));
        text(&mut svg, x0 + w, y0 + h + 14.0, "end", 10, &format!("ISI {xmax}"));
        text(&mut svg, x0 - 4.0, y0, "end", 10, &format!("{ymax:.2}"));
        text(&mut svg, x0 - 4.0, y0 + h, "end", 10, "0");
        let map = |(x, y): (f64, f64)| (x0 + (x - xmin) / (xmax - xmin).max(1.0) * w, y0 + h - y / ymax * h);
        let mut path = String::new();
        for (i, &p) in points.iter().enumerate() {
            let (x, y) = map(p);
            let _ = write!(path, "{}{x:.1},{y:.1} ", if i == 0 { "M" } else { "L" });
            let _ = write!(svg, r##"<circle cx="{x:.1}" cy="{y:.1}" r="2.5" fill="#1f77b4"/>"##);
        }
        let _ = write!(svg, r##"<path d="{path}" fill="none" stroke="#1f77b4" stroke-width="1.5"/>"##);
    }
    svg.push_str("</svg>\n");
    svg
}
