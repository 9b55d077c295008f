//! Tuning curves and the one-shot trajectory fit, both from one batch run of M copies.

use super::{decode, design, SeqGenError, SeqGenParams, Trajectory};
use crate::BatchEngine;
use s2_proto::{Limits, PerNeuron};
use serde::Serialize;

/// The integer modulatory ISIs the paper searches: [5, 50), M = 45.
pub const ISI_GRID: std::ops::Range<u32> = 5..50;

/// One point of the tuning curves.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CurvePoint {
    /// The modulatory ISI of this point, in steps (from `ISI_GRID`).
    pub isi: u32,
    /// Mean steps per complete dwell when the rotation drive has this ISI.
    pub dwell: Option<f64>,
    /// Mean readout spikes per step (during its node's dwells) when the readout drive has this ISI.
    pub readout_rate: Option<f64>,
    /// Whether the rotation run was clean after warm-up: every dwell ended with one handover to
    /// the next node in the direction in force, none lasted much longer than the others (no
    /// stall) and the WTA was still firing at the end.
    pub clean_rotation: bool,
}

/// Dwells that start before this step are warm-up: the gain traces (alpha 0.99) are still rising.
pub fn warmup_steps(params: &SeqGenParams) -> u32 {
    (params.steps / 4).max(400).min(params.steps / 2)
}

fn after_warmup(mut trajectory: Trajectory, warmup: u32) -> Trajectory {
    for dwell in &mut trajectory.dwells {
        dwell.complete &= dwell.start >= warmup;
    }
    trajectory.dwell_per_node = super::decode::dwell_per_node(&trajectory.dwells, trajectory.nodes);
    trajectory
}

/// One copy of a batch: its trajectory (dwells before the warm-up marked incomplete) and
/// whether its rotation was clean.
struct CopyRun {
    trajectory: Trajectory,
    clean: bool,
}

/// Whether a run of `control` was clean from `warmup` on: at least two complete dwells, each
/// dwell that ended handed over to the next node in the direction in force, the last (cut by
/// the run's end) no longer than the longest complete one and a T_ISI, and the WTA firing in the
/// last T_ISI steps (`last_spike`).
pub(super) fn clean(
    trajectory: &Trajectory,
    control: &super::Control,
    t_isi: u32,
    steps: u32,
    last_spike: Option<u32>,
) -> bool {
    use super::Direction;
    let nodes = trajectory.nodes;
    let complete: Vec<_> = trajectory.dwells.iter().filter(|d| d.complete).collect();
    let handovers_clean = trajectory.dwells.windows(2).filter(|w| w[0].complete).all(|w| {
        let step = (w[1].node + nodes - w[0].node) % nodes;
        match control.direction_at(w[1].start) {
            Direction::Ascending => step == 1,
            Direction::Descending => step == nodes - 1,
            Direction::Hold => false,
        }
    });
    let longest = complete.iter().map(|d| d.len()).max().unwrap_or(0);
    let no_stall = trajectory.dwells.last().is_some_and(|last| last.len() <= longest + t_isi);
    let alive = last_spike.is_some_and(|step| step + t_isi >= steps);
    complete.len() >= 2 && handovers_clean && no_stall && alive
}

/// Run one batch of copies of `params`, copy k with control `vary(k, &mut control)`.
fn batch(
    params: &SeqGenParams,
    copies: usize,
    vary: impl Fn(usize, &mut super::Control),
) -> Result<Vec<CopyRun>, SeqGenError> {
    // The batch reads spikes only: no copy records voltages.
    let base = design(&SeqGenParams { record_voltages: false, ..params.clone() })?;
    let controls: Vec<_> = (0..copies)
        .map(|k| {
            let mut control = params.control.clone();
            vary(k, &mut control);
            control
        })
        .collect();
    let stimuli: Vec<_> = controls.iter().map(|control| control.stimulus(params.steps)).collect();
    let engine = BatchEngine::new(&base.job.network, &stimuli, &base.job.run, &Limits::default())?;
    let threads = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    let warmup = warmup_steps(params);
    engine
        .run(threads)
        .iter()
        .zip(&controls)
        .map(|(result, control)| {
            let trajectory = after_warmup(decode(result, params.design.nodes, None)?, warmup);
            let wta = result.populations.iter().position(|p| p == super::names::WTA).map(|i| i as u32);
            let last_spike = result.spikes().filter(|s| Some(s.population) == wta).map(|s| s.step).max();
            let clean = clean(&trajectory, control, params.design.t_isi, params.steps, last_spike);
            Ok(CopyRun { trajectory, clean })
        })
        .collect()
}

fn mean(values: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let values: Vec<f64> = values.flatten().collect();
    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
}

/// The curves ISI → dwell (rotation) and ISI → readout rate (radius) over [`ISI_GRID`]: one batch
/// varies the rotation drive, one the readout drive, each with every other input as in `params`.
pub fn tuning_curves(params: &SeqGenParams) -> Result<Vec<CurvePoint>, SeqGenError> {
    let isis: Vec<u32> = ISI_GRID.collect();
    let rotation = batch(params, isis.len(), |k, c| c.speed_isi = PerNeuron::Scalar(isis[k] as f64))?;
    let readout = batch(params, isis.len(), |k, c| c.radius_isi = PerNeuron::Scalar(isis[k]))?;
    Ok(isis
        .iter()
        .zip(rotation.iter().zip(&readout))
        .map(|(&isi, (rot, out))| CurvePoint {
            isi,
            dwell: mean(rot.trajectory.dwell_per_node.iter().copied()),
            readout_rate: mean(out.trajectory.rate_per_node().into_iter()),
            clean_rotation: rot.clean,
        })
        .collect())
}

/// The rotation-drive ISI, to a quarter step, at which `curve` puts a dwell of `dwell` steps:
/// its clean points interpolated linearly (the dwell is strictly monotonic in the ISI), so that
/// the wanted dwell falls between two whole ISIs' dwells rather than on the nearer one. A dwell
/// outside the clean points' range is refused naming that range, never clamped.
pub fn speed_for_dwell(curve: &[CurvePoint], dwell: f64) -> Result<f64, SeqGenError> {
    let points: Vec<(f64, f64)> =
        curve.iter().filter(|p| p.clean_rotation).filter_map(|p| Some((p.isi as f64, p.dwell?))).collect();
    let refused = |message: String| SeqGenError::Parameter { field: "dwell", message };
    let (Some(&(first_isi, shortest)), Some(&(_, longest))) = (points.first(), points.last()) else {
        return Err(refused("the tuning curve has no clean point".into()));
    };
    if !(shortest..=longest).contains(&dwell) {
        return Err(refused(format!(
            "{dwell} steps is outside the reachable dwells, {shortest:.1} to {longest:.1} steps"
        )));
    }
    let isi = points
        .windows(2)
        .find(|w| w[0].1 <= dwell && dwell <= w[1].1)
        .map_or(first_isi, |w| w[0].0 + (w[1].0 - w[0].0) * (dwell - w[0].1) / (w[1].1 - w[0].1));
    Ok(super::quarter_step(isi))
}

/// Rotation-drive ISIs, one per node, that meet `wanted` dwells (one per node) in `params`'
/// design: read off `curve` first ([`speed_for_dwell`]), then corrected by runs of the design —
/// with its neighbours at other speeds, a node's dwell moves off the curve, which was measured
/// with every node alike — each node's ISI moved by half its miss over the curve's local slope,
/// until every node is within 2 % (or after twelve runs: the best of them). Refused when a node
/// stays more than 5 % off (its neighbours' speeds put the wanted dwell out of its reach).
pub fn speeds_for_dwells(params: &SeqGenParams, curve: &[CurvePoint], wanted: &[f64]) -> Result<Vec<f64>, SeqGenError> {
    if wanted.len() != params.design.nodes as usize {
        return Err(SeqGenError::Parameter {
            field: "dwell",
            message: format!("{} dwells for {} nodes", wanted.len(), params.design.nodes),
        });
    }
    let mut isis: Vec<f64> = wanted.iter().map(|&d| speed_for_dwell(curve, d)).collect::<Result<_, _>>()?;
    let points: Vec<(f64, f64)> = curve.iter().filter_map(|p| Some((p.isi as f64, p.dwell?))).collect();
    let slope = |isi: f64| {
        points
            .windows(2)
            .find(|w| isi <= w[1].0)
            .or(points.windows(2).last())
            .map_or(1.0, |w| ((w[1].1 - w[0].1) / (w[1].0 - w[0].0)).max(0.1))
    };
    let (fastest, slowest) = (ISI_GRID.start as f64, (ISI_GRID.end - 1) as f64);
    // A node's dwell is a staircase of whole steps in its ISI and moves with its neighbours'
    // speeds: half corrections, and the round whose worst miss was least, with its dwells.
    let mut best: Option<(Vec<f64>, f64, Vec<Option<f64>>)> = None;
    for _ in 0..12 {
        let speeds = isis.clone();
        let run = batch(params, 1, |_, c| c.speed_isi = PerNeuron::Each(speeds.clone()))?;
        let got = run.into_iter().next().map(|copy| copy.trajectory.dwell_per_node).unwrap_or_default();
        let misses: Vec<f64> = wanted
            .iter()
            .enumerate()
            .map(|(node, want)| got.get(node).copied().flatten().map_or(f64::INFINITY, |g| want - g))
            .collect();
        let worst = misses.iter().zip(wanted).map(|(miss, want)| miss.abs() / want).fold(0.0, f64::max);
        let met = worst <= 0.02;
        if best.as_ref().is_none_or(|b| worst < b.1) {
            best = Some((isis.clone(), worst, got));
        }
        if met {
            break;
        }
        for (isi, miss) in isis.iter_mut().zip(&misses).filter(|(_, miss)| miss.is_finite()) {
            *isi = super::quarter_step((*isi + 0.5 * miss / slope(*isi)).clamp(fastest, slowest));
        }
    }
    let (isis, _, got) = best.expect("at least one round ran");
    // Within 5 %, or refused: never a speed silently off.
    for (node, want) in wanted.iter().enumerate() {
        let got = got.get(node).copied().flatten().unwrap_or(f64::NAN);
        if got.is_nan() || (got - want).abs() > 0.05 * want {
            return Err(SeqGenError::Parameter {
                field: "dwell",
                message: format!(
                    "node {node}: wanted {want:.1} steps, the nearest it reaches beside the other nodes' speeds is {got:.1}"
                ),
            });
        }
    }
    Ok(isis)
}

/// Rotation-drive ISIs that meet `dwell` (one for every node, or one per node) in `params`'
/// design, through its tuning curve (one batch run, and for per-node dwells the correcting runs
/// of [`speeds_for_dwells`]): what `s2 seqgen … --dwell` and the Python package's `dwell=` do.
pub fn speed_isi_for_dwells(params: &SeqGenParams, dwell: &PerNeuron<f64>) -> Result<PerNeuron<f64>, SeqGenError> {
    let curve = tuning_curves(params)?;
    Ok(match dwell {
        PerNeuron::Scalar(d) => PerNeuron::Scalar(speed_for_dwell(&curve, *d)?),
        PerNeuron::Each(ds) => PerNeuron::Each(speeds_for_dwells(params, &curve, ds)?),
    })
}

/// A target radius as a function of the angle phi ∈ [0, 2π).
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// r = 1.
    Circle,
    /// A rose with `petals` petals: r = |cos(petals·phi/2)|.
    Rose {
        /// Number of petals.
        petals: u32,
    },
    /// A harmonically modulated circle: r = (1 + a·cos(k·phi)) / (1 + |a|).
    Harmonic {
        /// Number of modulation periods per turn.
        k: u32,
        /// Modulation depth, relative to the mean radius.
        a: f64,
    },
    /// Radii per node, from a file.
    PerNode(Vec<f64>),
}

impl Shape {
    /// Parse `circle`, `rose:5`, `harmonic:K,A`.
    pub fn parse(text: &str) -> Result<Shape, String> {
        let (kind, args) = text.split_once(':').unwrap_or((text, ""));
        let bad = |what: &str| format!("shape {text:?}: {what}");
        match kind {
            "circle" => Ok(Shape::Circle),
            "rose" => {
                let petals = args.parse().map_err(|_| bad("expected rose:PETALS, e.g. rose:5"))?;
                Ok(Shape::Rose { petals })
            }
            "harmonic" => {
                let (k, a) = args.split_once(',').ok_or_else(|| bad("expected harmonic:K,A, e.g. harmonic:3,0.5"))?;
                let k = k.trim().parse().map_err(|_| bad("K must be a whole number"))?;
                let a: f64 = a.trim().parse().map_err(|_| bad("A must be a number"))?;
                if !a.is_finite() {
                    return Err(bad("A must be finite"));
                }
                Ok(Shape::Harmonic { k, a })
            }
            _ => Err(bad("expected circle, rose:PETALS, harmonic:K,A or a CSV file")),
        }
    }

    /// Target radius of each of `nodes` nodes, scaled so that the largest is 1.
    pub fn targets(&self, nodes: u32) -> Result<Vec<f64>, String> {
        let phi = |i: u32| std::f64::consts::TAU * i as f64 / nodes as f64;
        let raw: Vec<f64> = match self {
            Shape::Circle => vec![1.0; nodes as usize],
            Shape::Rose { petals } => (0..nodes).map(|i| (*petals as f64 * phi(i) / 2.0).cos().abs()).collect(),
            Shape::Harmonic { k, a } => (0..nodes).map(|i| 1.0 + a * (*k as f64 * phi(i)).cos()).collect(),
            Shape::PerNode(radii) => {
                if radii.len() != nodes as usize {
                    return Err(format!("the file has {} radii for {nodes} nodes", radii.len()));
                }
                radii.clone()
            }
        };
        if raw.iter().any(|r| !r.is_finite() || *r < 0.0) {
            return Err("target radii must be finite and ≥ 0".into());
        }
        let max = raw.iter().copied().fold(0.0, f64::max);
        if max <= 0.0 {
            return Err("the target is zero everywhere".into());
        }
        Ok(raw.iter().map(|r| r / max).collect())
    }
}

/// The result of a fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Fit {
    /// Target radius per node, as given (largest 1).
    pub targets: Vec<f64>,
    /// Chosen readout ISI per node.
    pub isis: Vec<u32>,
    /// Radius the chosen ISI gives each node, in the batch's normalisation.
    pub achieved: Vec<f64>,
    /// Mean squared error between the targets and the achieved radii.
    pub mse: f64,
    /// Readout rate that maps to r = 1: the largest per-node rate in the batch.
    pub max_rate: f64,
}

impl Fit {
    /// `params` with the fitted readout ISIs: the design to run.
    pub fn apply(&self, params: &SeqGenParams) -> SeqGenParams {
        let mut fitted = params.clone();
        fitted.control.radius_isi = PerNeuron::Each(self.isis.clone());
        fitted
    }
}

/// Fit per-node readout ISIs to `targets` (one per node, max 1) by one batch of M = 45 copies,
/// copy k driving every readout neuron at ISI 5 + k; each node takes the ISI of least squared
/// error. Rotation is untouched (the readout does not feed back).
pub fn fit(params: &SeqGenParams, targets: &[f64]) -> Result<Fit, SeqGenError> {
    if targets.len() != params.design.nodes as usize {
        return Err(SeqGenError::Parameter {
            field: "targets",
            message: format!("{} targets for {} nodes", targets.len(), params.design.nodes),
        });
    }
    let isis: Vec<u32> = ISI_GRID.collect();
    let runs = batch(params, isis.len(), |k, c| c.radius_isi = PerNeuron::Scalar(isis[k]))?;
    let rates: Vec<Vec<Option<f64>>> = runs.iter().map(|copy| copy.trajectory.rate_per_node()).collect();
    let max_rate = rates.iter().flatten().flatten().copied().fold(0.0, f64::max);
    if max_rate <= 0.0 {
        return Err(SeqGenError::Parameter {
            field: "steps",
            message: "no readout spikes after warm-up: run more steps".into(),
        });
    }
    let mut chosen = Vec::new();
    let mut achieved = Vec::new();
    for (node, &target) in targets.iter().enumerate() {
        let best = (0..isis.len())
            .filter_map(|k| rates[k][node].map(|rate| (k, rate / max_rate)))
            .min_by(|a, b| (a.1 - target).powi(2).total_cmp(&(b.1 - target).powi(2)));
        let Some((k, r)) = best else {
            return Err(SeqGenError::Parameter {
                field: "steps",
                message: format!("node {node} had no complete dwell after warm-up: run more steps"),
            });
        };
        chosen.push(isis[k]);
        achieved.push(r);
    }
    let mse = targets.iter().zip(&achieved).map(|(t, a)| (t - a).powi(2)).sum::<f64>() / targets.len() as f64;
    Ok(Fit { targets: targets.to_vec(), isis: chosen, achieved, mse, max_rate })
}

/// The dwell curve's shape: the least-squares fit of `dwell ≈ offset + scale·e^(rate·isi)` (the
/// paper calls the ISI relation roughly exponential) beside a pure exponential
/// `dwell ≈ e^(log_scale + pure_rate·isi)`, each with its RMS residual relative to the dwell.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DwellShape {
    /// `offset` of the offset exponential.
    pub offset: f64,
    /// `scale` of the offset exponential.
    pub scale: f64,
    /// `rate` of the offset exponential, per ISI step (searched over 0.0001..=0.2).
    pub rate: f64,
    /// RMS of (fit − dwell) / dwell for the offset exponential.
    pub residual: f64,
    /// Growth rate of the pure exponential (fitted to the logarithm of the dwell).
    pub pure_rate: f64,
    /// RMS of (fit − dwell) / dwell for the pure exponential.
    pub pure_residual: f64,
}

/// The shape of the dwell curve of `points` (those with a dwell); `None` with fewer than three.
pub fn dwell_shape(points: &[CurvePoint]) -> Option<DwellShape> {
    let (xs, ys): (Vec<f64>, Vec<f64>) = points.iter().filter_map(|p| Some((p.isi as f64, p.dwell?))).unzip();
    let n = xs.len() as f64;
    if xs.len() < 3 {
        return None;
    }
    let relative_rms = |fit: &dyn Fn(f64) -> f64| {
        (xs.iter().zip(&ys).map(|(&x, &y)| ((fit(x) - y) / y).powi(2)).sum::<f64>() / n).sqrt()
    };
    // For a given rate the offset and scale are a linear least-squares problem.
    let linear = |rate: f64| {
        let e: Vec<f64> = xs.iter().map(|x| (rate * x).exp()).collect();
        let (se, sy) = (e.iter().sum::<f64>(), ys.iter().sum::<f64>());
        let see = e.iter().map(|v| v * v).sum::<f64>();
        let sey = e.iter().zip(&ys).map(|(v, y)| v * y).sum::<f64>();
        let scale = (n * sey - se * sy) / (n * see - se * se);
        ((sy - scale * se) / n, scale)
    };
    let (offset, scale, rate, residual) = (1..=2000)
        .map(|k| {
            let rate = k as f64 * 1e-4;
            let (offset, scale) = linear(rate);
            (offset, scale, rate, relative_rms(&|x| offset + scale * (rate * x).exp()))
        })
        .min_by(|a, b| a.3.total_cmp(&b.3))?;
    let (mx, ml) = (xs.iter().sum::<f64>() / n, ys.iter().map(|y| y.ln()).sum::<f64>() / n);
    let pure_rate = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y.ln() - ml)).sum::<f64>()
        / xs.iter().map(|x| (x - mx).powi(2)).sum::<f64>();
    let log_scale = ml - pure_rate * mx;
    let pure_residual = relative_rms(&|x| (log_scale + pure_rate * x).exp());
    Some(DwellShape { offset, scale, rate, residual, pure_rate, pure_residual })
}
