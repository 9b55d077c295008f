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
    /// Whether every handover of the rotation run went to the next node.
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
    trajectory
}

/// Run one batch of copies of `params`, copy k with control `vary(k, &mut control)`.
fn batch(
    params: &SeqGenParams,
    copies: usize,
    vary: impl Fn(usize, &mut super::Control),
) -> Result<Vec<Trajectory>, SeqGenError> {
    let base = design(params)?;
    let stimuli: Vec<_> = (0..copies)
        .map(|k| {
            let mut control = params.control.clone();
            vary(k, &mut control);
            control.stimulus(params.steps)
        })
        .collect();
    let engine = BatchEngine::new(&base.job.network, &stimuli, &base.job.run, &Limits::default())?;
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let warmup = warmup_steps(params);
    engine
        .run(threads)
        .iter()
        .map(|result| Ok(after_warmup(decode(result, params.design.nodes, None)?, warmup)))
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
    let rotation = batch(params, isis.len(), |k, c| c.speed_isi = PerNeuron::Scalar(isis[k]))?;
    let readout = batch(params, isis.len(), |k, c| c.radius_isi = PerNeuron::Scalar(isis[k]))?;
    Ok(isis
        .iter()
        .zip(rotation.iter().zip(&readout))
        .map(|(&isi, (rot, out))| CurvePoint {
            isi,
            dwell: mean(rot.dwell_per_node.iter().copied()),
            readout_rate: mean(out.rate_per_node().into_iter()),
            clean_rotation: rot.rotation == super::Rotation::Ascending || rot.rotation == super::Rotation::Descending,
        })
        .collect())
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
    let rates: Vec<Vec<Option<f64>>> = runs.iter().map(|t| t.rate_per_node()).collect();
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
