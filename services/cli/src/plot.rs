//! SVG plots, written by hand to keep the command line free of a plotting stack.

use anyhow::{Context, Result};
use s2_proto::RunResult;
use std::fmt::Write;
use std::path::Path;

/// Most spikes drawn in one raster; beyond this the plot says it is truncated.
const MAX_DRAWN_SPIKES: usize = 200_000;

const PALETTE: [&str; 8] = ["#1f77b4", "#d62728", "#9467bd", "#2ca02c", "#ff7f0e", "#8c564b", "#e377c2", "#17becf"];

pub fn write(path: &Path, svg: &str) -> Result<()> {
    std::fs::write(path, svg).with_context(|| format!("writing {}", path.display()))
}

/// A spike raster: one band per population with spikes, neurons bottom to top, steps left to right.
pub fn raster(result: &RunResult) -> String {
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

pub fn header(width: f64, height: f64) -> String {
    format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" viewBox="0 0 {width} {height}" font-family="sans-serif"><rect width="100%" height="100%" fill="white"/>"#
    )
}

pub fn text(svg: &mut String, x: f64, y: f64, anchor: &str, size: u32, content: &str) {
    let escaped = content.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;");
    let _ = write!(
        svg,
        r#"<text x="{x:.1}" y="{y:.1}" text-anchor="{anchor}" font-size="{size}" dominant-baseline="middle">{escaped}</text>"#
    );
}
