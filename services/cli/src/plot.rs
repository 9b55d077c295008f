//! Plots, written as SVG by hand to keep the command line free of a plotting stack (PNG is the
//! same SVG rendered by resvg): every axis with ticks and values, one colour per population
//! across plots, trajectories coloured by time.

use anyhow::{Context, Result};
use s2_engine::seqgen::CurvePoint;
use s2_proto::RunResult;
use std::fmt::Write;
use std::path::Path;

/// Most spikes drawn in one raster; beyond this the plot says it is truncated.
const MAX_DRAWN_SPIKES: usize = 200_000;

/// Most voltage traces drawn in one plot; beyond this the plot says how many it left out.
const MAX_DRAWN_TRACES: usize = 8;

/// Colours by population index in the network, so a population keeps its colour in every plot.
const PALETTE: [&str; 8] = ["#1f77b4", "#d62728", "#9467bd", "#2ca02c", "#ff7f0e", "#8c564b", "#e377c2", "#17becf"];

/// A population's colour.
fn colour(population: usize) -> &'static str {
    PALETTE[population % PALETTE.len()]
}

/// Write `svg` to `path`: as it is, or rendered to PNG where the name ends in `.png`.
pub(crate) fn write(path: &Path, svg: &str) -> Result<()> {
    let png = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("png"));
    let bytes = if png { png_of(svg)? } else { svg.as_bytes().to_vec() };
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// `svg` rendered to PNG at twice its size, its text in the system's sans-serif font.
fn png_of(svg: &str) -> Result<Vec<u8>> {
    use resvg::{tiny_skia, usvg};
    let mut options = usvg::Options::default();
    let fonts = options.fontdb_mut();
    fonts.load_system_fonts();
    // Our SVG asks for `sans-serif`: the first of the usual sans families this system has, else
    // any. Text would be left out without a font: say so rather than draw a figure without labels.
    let families: Vec<String> =
        fonts.faces().flat_map(|face| face.families.iter().map(|(name, _)| name.clone())).collect();
    let sans = ["DejaVu Sans", "Liberation Sans", "Noto Sans", "FreeSans", "Arial"]
        .into_iter()
        .find(|wanted| families.iter().any(|f| f == wanted))
        .map(str::to_string)
        .or_else(|| families.first().cloned())
        .context(
            "a PNG figure needs a system font for its text (Debian: apt-get install fonts-dejavu-core); SVG needs none",
        )?;
    fonts.set_sans_serif_family(sans);
    let tree = usvg::Tree::from_str(svg, &options).context("reading our own SVG")?;
    let size = tree.size().to_int_size().scale_by(2.0).context("the figure's size")?;
    let mut pixmap = tiny_skia::Pixmap::new(size.width(), size.height()).context("a figure too large for PNG")?;
    resvg::render(&tree, tiny_skia::Transform::from_scale(2.0, 2.0), &mut pixmap.as_mut());
    pixmap.encode_png().context("encoding the PNG")
}

/// About `count` round tick values (steps of 1, 2 or 5 times a power of ten) covering `lo..=hi`,
/// with the decimals their labels need.
fn ticks(lo: f64, hi: f64, count: usize) -> (Vec<f64>, usize) {
    let span = (hi - lo).abs().max(f64::MIN_POSITIVE);
    let raw = span / count.max(1) as f64;
    let power = 10f64.powf(raw.log10().floor());
    // The round step whose tick count comes nearest the count asked for.
    let off = |step: f64| (span / step - count as f64).abs();
    let step = [1.0, 2.0, 5.0, 10.0]
        .map(|m| m * power)
        .into_iter()
        .min_by(|a, b| off(*a).total_cmp(&off(*b)))
        .unwrap_or(power);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    let decimals = if step >= 1.0 { 0 } else { (-step.log10().floor()) as usize };
    ((first..=last).map(|k| k as f64 * step).collect(), decimals)
}

/// Tick marks and values along the bottom edge of a panel: `map` takes a value to x.
fn x_axis(svg: &mut String, (lo, hi): (f64, f64), y: f64, map: &dyn Fn(f64) -> f64, label: &str, x_label: f64) {
    let (values, decimals) = ticks(lo, hi, 8);
    for v in values {
        let x = map(v);
        let _ = write!(svg, r##"<line x1="{x:.1}" x2="{x:.1}" y1="{y:.1}" y2="{:.1}" stroke="#666"/>"##, y + 4.0);
        text(svg, x, y + 13.0, "middle", 9, &format!("{v:.decimals$}"));
    }
    text(svg, x_label, y + 27.0, "middle", 10, label);
}

/// Tick marks, values and light grid lines along the left edge of a panel: `map` takes a
/// value to y; the grid runs to `right`.
fn y_axis(svg: &mut String, (lo, hi): (f64, f64), x: f64, right: f64, map: &dyn Fn(f64) -> f64, count: usize) {
    let (values, decimals) = ticks(lo, hi, count);
    for v in values {
        let y = map(v);
        let _ = write!(svg, r##"<line x1="{:.1}" x2="{x:.1}" y1="{y:.1}" y2="{y:.1}" stroke="#666"/>"##, x - 4.0);
        let _ = write!(svg, r##"<line x1="{x:.1}" x2="{right:.1}" y1="{y:.1}" y2="{y:.1}" stroke="#eee"/>"##);
        text(svg, x - 6.0, y, "end", 9, &format!("{v:.decimals$}"));
    }
}

/// A spike raster: one band per population with spikes, neurons bottom to top, steps left to right.
pub(crate) fn raster(result: &RunResult) -> String {
    let shown: Vec<usize> =
        (0..result.populations.len()).filter(|&p| result.spikes().any(|s| s.population as usize == p)).collect();
    let sizes = &result.sizes;
    let steps = result.summary.steps.max(1) as f64;
    let (left, right, top, band, gap) = (130.0, 20.0, 40.0, 120.0, 18.0);
    let width = 960.0;
    let height = top + shown.len().max(1) as f64 * (band + gap) + 40.0;
    let plot_width = width - left - right;
    let mut svg = header(width, height);
    let total = result.spikes().count();
    let title = if total > MAX_DRAWN_SPIKES {
        format!("{} — first {MAX_DRAWN_SPIKES} of {total} spikes", result.job_name)
    } else {
        format!("{} — {total} spikes", result.job_name)
    };
    text(&mut svg, width / 2.0, 22.0, "middle", 15, &title);
    let x_of = |step: f64| left + step / steps * plot_width;
    for (row, &p) in shown.iter().enumerate() {
        let y0 = top + row as f64 * (band + gap);
        let rows = sizes[p].max(1) as f64;
        let y_of = |neuron: f64| y0 + band - (neuron + 0.5) / rows * band;
        y_axis(&mut svg, (0.0, rows - 1.0), left, left + plot_width, &y_of, 4);
        let _ = write!(
            svg,
            r##"<rect x="{left}" y="{y0}" width="{plot_width}" height="{band}" fill="none" stroke="#999"/>"##
        );
        text(&mut svg, left - 34.0, y0 + band / 2.0, "end", 12, &result.populations[p]);
        let tick = (band / rows).clamp(0.6, 6.0);
        let _ = write!(svg, r#"<g stroke="{}" stroke-width="1.2">"#, colour(p));
        for s in result.spikes().filter(|s| s.population as usize == p).take(MAX_DRAWN_SPIKES) {
            let (x, y) = (x_of(s.step as f64 + 0.5), y_of(s.neuron as f64));
            let _ =
                write!(svg, r#"<line x1="{x:.1}" x2="{x:.1}" y1="{:.1}" y2="{:.1}"/>"#, y - tick / 2.0, y + tick / 2.0);
        }
        svg.push_str("</g>");
    }
    let axis_y = top + shown.len().max(1) as f64 * (band + gap) - gap;
    x_axis(&mut svg, (0.0, steps), axis_y, &x_of, "step", left + plot_width / 2.0);
    text(&mut svg, 16.0, top + 8.0, "start", 10, "neuron");
    svg.push_str("</svg>\n");
    svg
}

/// The recorded membrane voltages, one panel per trace (at most [`MAX_DRAWN_TRACES`]), each
/// in its population's colour, against the step.
pub(crate) fn voltages(result: &RunResult) -> String {
    let traces = &result.voltages;
    let drawn = traces.len().min(MAX_DRAWN_TRACES);
    let (left, right, top, panel, gap) = (90.0, 20.0, 40.0, 110.0, 22.0);
    let width = 960.0;
    let height = top + drawn.max(1) as f64 * (panel + gap) + 40.0;
    let plot_width = width - left - right;
    let steps = result.summary.steps.max(1) as f64;
    let mut svg = header(width, height);
    let title = match traces.len() {
        0 => format!("{} — no voltage was recorded (record.voltages)", result.job_name),
        n if n > drawn => format!("{} — membrane voltage, first {drawn} of {n} traces", result.job_name),
        _ => format!("{} — membrane voltage", result.job_name),
    };
    text(&mut svg, width / 2.0, 22.0, "middle", 15, &title);
    let x_of = |step: f64| left + step / steps * plot_width;
    for (k, trace) in traces.iter().take(drawn).enumerate() {
        let y0 = top + k as f64 * (panel + gap);
        let finite = || trace.values.iter().copied().filter(|v| v.is_finite()).map(f64::from);
        let (lo, hi) = (finite().fold(f64::INFINITY, f64::min), finite().fold(f64::NEG_INFINITY, f64::max));
        let (lo, hi) = if lo.is_finite() { (lo.min(0.0), hi.max(lo + 1e-6)) } else { (0.0, 1.0) };
        let y_of = |v: f64| y0 + panel - (v - lo) / (hi - lo) * panel;
        y_axis(&mut svg, (lo, hi), left, left + plot_width, &y_of, 4);
        let _ = write!(
            svg,
            r##"<rect x="{left}" y="{y0}" width="{plot_width}" height="{panel}" fill="none" stroke="#999"/>"##
        );
        let label = format!("{}[{}]", trace.population, trace.neuron);
        text(&mut svg, left + 6.0, y0 + 10.0, "start", 11, &label);
        let population = result.populations.iter().position(|p| *p == trace.population).unwrap_or(0);
        let mut path = String::new();
        for (t, v) in trace.values.iter().enumerate().filter(|(_, v)| v.is_finite()) {
            let (x, y) = (x_of(t as f64 + 0.5), y_of(f64::from(*v)));
            let _ = write!(path, "{}{x:.1},{y:.1} ", if path.is_empty() { "M" } else { "L" });
        }
        let _ = write!(svg, r#"<path d="{path}" fill="none" stroke="{}" stroke-width="1"/>"#, colour(population));
    }
    let axis_y = top + drawn.max(1) as f64 * (panel + gap) - gap;
    x_axis(&mut svg, (0.0, steps), axis_y, &x_of, "step", left + plot_width / 2.0);
    text(&mut svg, 14.0, top + 8.0, "start", 10, "V");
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

/// The points of a polar panel centred at (cx, cy) with radius `scale` for r = 1.
fn place(points: &[(f64, f64)], cx: f64, cy: f64, scale: f64) -> Vec<(f64, f64)> {
    points.iter().map(|&(phi, r)| (cx + scale * r * phi.cos(), cy - scale * r * phi.sin())).collect()
}

fn path_of(points: &[(f64, f64)], closed: bool) -> String {
    let mut path = String::new();
    for (k, &(x, y)) in points.iter().enumerate() {
        let _ = write!(path, "{}{x:.1},{y:.1} ", if k == 0 { "M" } else { "L" });
    }
    if closed && !points.is_empty() {
        path.push('Z');
    }
    path
}

/// A colour of the time scale for `share` ∈ [0, 1] of the way: dark blue, through teal and
/// green, to yellow (the stops of viridis).
fn time_colour(share: f64) -> String {
    const STOPS: [(f64, f64, f64); 5] =
        [(68.0, 1.0, 84.0), (59.0, 82.0, 139.0), (33.0, 145.0, 140.0), (94.0, 201.0, 98.0), (253.0, 231.0, 37.0)];
    let at = share.clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let (k, f) = ((at.floor() as usize).min(STOPS.len() - 2), at - at.floor().min((STOPS.len() - 2) as f64));
    let mix = |a: f64, b: f64| (a + (b - a) * f).round() as u8;
    let ((r0, g0, b0), (r1, g1, b1)) = (STOPS[k], STOPS[k + 1]);
    format!("#{:02x}{:02x}{:02x}", mix(r0, r1), mix(g0, g1), mix(b0, b1))
}

/// A polar trajectory: `achieved` solid, `target` dashed; points are (phi, r) with r = 1 the
/// largest radius. With `steps` (one per achieved point, in time order) the trajectory is
/// coloured by time, with its scale, so that reversals show; points of radius 0 before the
/// first real one (a dwell cut by the start) are left out, so no line runs from the centre.
pub(crate) fn polar(
    title: &str,
    target: Option<&[(f64, f64)]>,
    achieved: &[(f64, f64)],
    steps: Option<&[u32]>,
) -> String {
    let (width, height) = (560.0, 640.0);
    let (cx, cy, scale) = (280.0, 320.0, 220.0);
    let mut svg = header(width, height);
    text(&mut svg, width / 2.0, 22.0, "middle", 15, title);
    for ring in [0.25, 0.5, 0.75, 1.0] {
        let _ = write!(svg, r##"<circle cx="{cx}" cy="{cy}" r="{:.1}" fill="none" stroke="#ddd"/>"##, scale * ring);
        text(&mut svg, cx + 3.0, cy - scale * ring - 6.0, "start", 9, &format!("r {ring}"));
    }
    for k in 0..8 {
        let phi = std::f64::consts::TAU * k as f64 / 8.0;
        let (x, y) = (cx + scale * phi.cos(), cy - scale * phi.sin());
        let _ = write!(svg, r##"<line x1="{cx}" y1="{cy}" x2="{x:.1}" y2="{y:.1}" stroke="#eee"/>"##);
        let (lx, ly) = (cx + (scale + 16.0) * phi.cos(), cy - (scale + 16.0) * phi.sin());
        text(&mut svg, lx, ly, "middle", 9, &format!("{}°", k * 45));
    }
    if let Some(target) = target {
        let _ = write!(
            svg,
            r##"<path d="{}" fill="none" stroke="#555" stroke-width="2" stroke-dasharray="6 4"/>"##,
            path_of(&place(target, cx, cy, scale), true)
        );
    }
    let skip = if steps.is_some() { achieved.iter().take_while(|p| p.1 == 0.0).count() } else { 0 };
    let points = place(&achieved[skip..], cx, cy, scale);
    match steps.map(|s| &s[skip.min(s.len())..]).filter(|s| s.len() == points.len() && points.len() > 1) {
        Some(times) => {
            let (first, last) = (times[0] as f64, *times.last().unwrap() as f64);
            let share = |t: u32| (t as f64 - first) / (last - first).max(1.0);
            for (w, t) in points.windows(2).zip(&times[1..]) {
                let _ = write!(
                    svg,
                    r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{}" stroke-width="2"/>"#,
                    w[0].0,
                    w[0].1,
                    w[1].0,
                    w[1].1,
                    time_colour(share(*t))
                );
            }
            // The time scale, from the first point's step to the last's.
            let (x0, y0, bar) = (130.0, height - 44.0, 300.0);
            for k in 0..60 {
                let x = x0 + bar * k as f64 / 60.0;
                let _ = write!(
                    svg,
                    r#"<rect x="{x:.1}" y="{y0}" width="{:.1}" height="10" fill="{}"/>"#,
                    bar / 60.0 + 0.5,
                    time_colour(k as f64 / 59.0)
                );
            }
            text(&mut svg, x0 - 6.0, y0 + 5.0, "end", 10, &format!("step {first}"));
            text(&mut svg, x0 + bar + 6.0, y0 + 5.0, "start", 10, &format!("step {last}"));
        }
        None => {
            let _ = write!(
                svg,
                r##"<path d="{}" fill="none" stroke="#d62728" stroke-width="2"/>"##,
                path_of(&points, target.is_some())
            );
        }
    }
    let legend = match (target.is_some(), steps.is_some()) {
        (true, _) => "dashed: target   solid: achieved",
        (false, true) => "trajectory, coloured by time",
        (false, false) => "achieved trajectory",
    };
    text(&mut svg, width / 2.0, height - 14.0, "middle", 11, legend);
    svg.push_str("</svg>\n");
    svg
}

/// Both tuning curves against the modulatory ISI, each on its own axes.
pub(crate) fn tuning_curves(curve: &[CurvePoint]) -> String {
    let (width, height) = (920.0, 440.0);
    let mut svg = header(width, height);
    text(&mut svg, width / 2.0, 22.0, "middle", 15, "sequence generator tuning curves");
    type Value = fn(&CurvePoint) -> Option<f64>;
    let panels: [(&str, &str, Value); 2] = [
        ("dwell per node (steps)", "rotation drive ISI (steps)", |p| p.dwell),
        ("readout spikes per step", "readout drive ISI (steps)", |p| p.readout_rate),
    ];
    for (k, (label, x_label, value)) in panels.iter().enumerate() {
        let (x0, y0, w, h) = (70.0 + k as f64 * 450.0, 50.0, 380.0, 320.0);
        let points: Vec<(f64, f64)> = curve.iter().filter_map(|p| value(p).map(|v| (p.isi as f64, v))).collect();
        let (xmin, xmax) = (curve.first().map_or(0.0, |p| p.isi as f64), curve.last().map_or(1.0, |p| p.isi as f64));
        let ymax = points.iter().map(|p| p.1).fold(0.0, f64::max).max(1e-9) * 1.1;
        let x_of = |x: f64| x0 + (x - xmin) / (xmax - xmin).max(1.0) * w;
        let y_of = |y: f64| y0 + h - y / ymax * h;
        y_axis(&mut svg, (0.0, ymax), x0, x0 + w, &y_of, 6);
        x_axis(&mut svg, (xmin, xmax), y0 + h, &x_of, x_label, x0 + w / 2.0);
        let _ = write!(svg, r##"<rect x="{x0}" y="{y0}" width="{w}" height="{h}" fill="none" stroke="#999"/>"##);
        text(&mut svg, x0 + w / 2.0, y0 - 12.0, "middle", 12, label);
        let placed: Vec<(f64, f64)> = points.iter().map(|&(x, y)| (x_of(x), y_of(y))).collect();
        for (x, y) in &placed {
            let _ = write!(svg, r##"<circle cx="{x:.1}" cy="{y:.1}" r="2.5" fill="#1f77b4"/>"##);
        }
        let _ =
            write!(svg, r##"<path d="{}" fill="none" stroke="#1f77b4" stroke-width="1.5"/>"##, path_of(&placed, false));
    }
    svg.push_str("</svg>\n");
    svg
}

/// The largest sequence generator that maps on one chip against the run's length (log axes):
/// ours for stored and procedural stimulus, and the paper's measured points.
pub(crate) fn max_size(rows: &[(u32, &str, u32)], paper: &[(u32, u32)]) -> String {
    let (width, height) = (640.0, 460.0);
    let (x0, y0, w, h) = (80.0, 50.0, 520.0, 330.0);
    let mut svg = header(width, height);
    text(&mut svg, width / 2.0, 22.0, "middle", 15, "largest network on one chip");
    let all_steps = rows.iter().map(|r| r.0).chain(paper.iter().map(|p| p.0));
    let all_nodes = rows.iter().map(|r| r.2).chain(paper.iter().map(|p| p.1)).filter(|&n| n > 0);
    let (smin, smax) = all_steps.fold((u32::MAX, 1), |(lo, hi), s| (lo.min(s), hi.max(s)));
    let (nmin, nmax) = all_nodes.fold((u32::MAX, 1), |(lo, hi), n| (lo.min(n), hi.max(n)));
    let (lx0, lx1) = ((smin.max(1) as f64).log10().floor(), (smax as f64).log10().ceil().max(1.0));
    let (ly0, ly1) = ((nmin.max(1) as f64).log10().floor(), (nmax as f64).log10().ceil().max(1.0));
    let x_of = |s: f64| x0 + (s.log10() - lx0) / (lx1 - lx0).max(1e-9) * w;
    let y_of = |n: f64| y0 + h - (n.log10() - ly0) / (ly1 - ly0).max(1e-9) * h;
    // Log axes: ticks at 1, 2 and 5 times each power of ten.
    let decade = |lo: f64, hi: f64| {
        (lo as i32..=hi as i32)
            .flat_map(|p| [1.0, 2.0, 5.0].map(|m| m * 10f64.powi(p)))
            .filter(move |v| v.log10() <= hi + 1e-9)
    };
    for v in decade(lx0, lx1) {
        let x = x_of(v);
        let _ = write!(svg, r##"<line x1="{x:.1}" x2="{x:.1}" y1="{y0}" y2="{:.1}" stroke="#eee"/>"##, y0 + h);
        text(&mut svg, x, y0 + h + 13.0, "middle", 9, &format!("{v}"));
    }
    for v in decade(ly0, ly1) {
        let y = y_of(v);
        let _ = write!(svg, r##"<line x1="{x0}" x2="{:.1}" y1="{y:.1}" y2="{y:.1}" stroke="#eee"/>"##, x0 + w);
        text(&mut svg, x0 - 6.0, y, "end", 9, &format!("{v}"));
    }
    let _ = write!(svg, r##"<rect x="{x0}" y="{y0}" width="{w}" height="{h}" fill="none" stroke="#999"/>"##);
    text(&mut svg, x0 + w / 2.0, y0 + h + 30.0, "middle", 10, "steps of the run");
    text(&mut svg, 14.0, y0 - 14.0, "start", 10, "WTA nodes");
    let (legend_x, mut legend_y) = (x0 + 16.0, y0 + h - 52.0);
    for (k, mode) in ["stored", "procedural"].iter().enumerate() {
        let points: Vec<(f64, f64)> =
            rows.iter().filter(|r| r.1 == *mode && r.2 > 0).map(|r| (x_of(r.0 as f64), y_of(r.2 as f64))).collect();
        let c = PALETTE[k];
        let _ = write!(svg, r#"<path d="{}" fill="none" stroke="{c}" stroke-width="2"/>"#, path_of(&points, false));
        for (x, y) in &points {
            let _ = write!(svg, r#"<circle cx="{x:.1}" cy="{y:.1}" r="3.5" fill="{c}"/>"#);
        }
        let _ = write!(svg, r#"<rect x="{legend_x:.1}" y="{:.1}" width="14" height="4" fill="{c}"/>"#, legend_y - 2.0);
        text(&mut svg, legend_x + 20.0, legend_y, "start", 10, &format!("s2gate, {mode} stimulus"));
        legend_y += 16.0;
    }
    for &(s, n) in paper {
        let (x, y) = (x_of(s as f64), y_of(n as f64));
        let _ = write!(
            svg,
            r##"<rect x="{:.1}" y="{:.1}" width="9" height="9" fill="none" stroke="#000" stroke-width="1.5"/>"##,
            x - 4.5,
            y - 4.5
        );
        text(&mut svg, x + 8.0, y - 8.0, "start", 9, &format!("paper: {n} at {s}"));
    }
    let _ = write!(
        svg,
        r##"<rect x="{:.1}" y="{:.1}" width="9" height="9" fill="none" stroke="#000" stroke-width="1.5"/>"##,
        legend_x + 2.0,
        legend_y - 4.5
    );
    text(&mut svg, legend_x + 20.0, legend_y, "start", 10, "the paper (SpiNNaker2, stored)");
    svg.push_str("</svg>\n");
    svg
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        let (values, decimals) = ticks(0.0, 2000.0, 8);
        assert_eq!((values.len(), values[1], decimals), (11, 200.0, 0));
        let (values, decimals) = ticks(0.0, 0.9, 4);
        assert_eq!((values.len(), decimals), (5, 1));
        assert!(values.iter().zip(&[0.0, 0.2, 0.4, 0.6, 0.8]).all(|(a, b)| (a - b).abs() < 1e-12));
        assert_eq!(ticks(5.0, 49.0, 8).0.first(), Some(&5.0));
    }

    #[test]
    fn the_time_scale_runs_from_dark_blue_to_yellow() {
        assert_eq!(time_colour(0.0), "#440154");
        assert_eq!(time_colour(1.0), "#fde725");
        assert_ne!(time_colour(0.3), time_colour(0.7));
    }
}
