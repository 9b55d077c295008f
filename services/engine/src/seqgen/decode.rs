//! From spikes to a polar trajectory: the angle from the active WTA node (phi_i = 2πi/N), the
//! radius from the readout firing rate during that node's dwell, divided by the maximum rate.

use super::names;
use s2_proto::RunResult;
use serde::Serialize;
use std::f64::consts::TAU;

/// One stretch of steps during which one WTA node was the active (most recently fired) one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Dwell {
    /// Index of the active WTA node, 0..N.
    pub node: u32,
    /// First step of the dwell.
    pub start: u32,
    /// Exclusive.
    pub end: u32,
    /// Spikes of the node's readout neuron during the dwell.
    pub readout_spikes: u32,
    /// False for the first and the last dwell of the run, which are cut by its start and end.
    pub complete: bool,
}

impl Dwell {
    /// Length of the dwell in steps.
    pub fn len(&self) -> u32 {
        self.end - self.start
    }

    /// Whether the dwell lasts no steps.
    pub fn is_empty(&self) -> bool {
        self.end == self.start
    }

    /// Readout spikes per step.
    pub fn rate(&self) -> f64 {
        if self.is_empty() {
            0.0
        } else {
            self.readout_spikes as f64 / self.len() as f64
        }
    }
}

/// Direction of rotation seen in the spikes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Rotation {
    /// Every handover goes to the next node (i to i + 1, modulo N).
    Ascending,
    /// Every handover goes to the previous node (i to i − 1, modulo N).
    Descending,
    /// No handover between nodes.
    Still,
    /// Handovers in both directions, or jumps by more than one node.
    Mixed,
}

/// One point of the trajectory: the dwell's node angle and its normalised readout rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PolarPoint {
    /// First step of the dwell.
    pub step_start: u32,
    /// End of the dwell, exclusive.
    pub step_end: u32,
    /// Index of the active WTA node.
    pub node: u32,
    /// The node's angle 2πi/N, in radians.
    pub phi: f64,
    /// Readout spikes per step during the dwell.
    pub rate: f64,
    /// Radius: `rate` divided by the trajectory's `max_rate` (0 when that is 0).
    pub r: f64,
    /// Cartesian x: r·cos(phi).
    pub x: f64,
    /// Cartesian y: r·sin(phi).
    pub y: f64,
}

/// The decoded run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Trajectory {
    /// Number of WTA nodes, N.
    pub nodes: u32,
    /// The dwells, in order of time.
    pub dwells: Vec<Dwell>,
    /// The rate that maps to r = 1: the largest complete-dwell rate, unless given.
    pub max_rate: f64,
    /// One point per dwell, in the same order.
    pub points: Vec<PolarPoint>,
    /// Direction of rotation the handovers show.
    pub rotation: Rotation,
    /// Mean steps per complete dwell, per node (`None` for nodes never seen completely).
    pub dwell_per_node: Vec<Option<f64>>,
    /// Mean steps between successive starts of the same node, over all nodes.
    pub rotation_period: Option<f64>,
}

/// Why a run result could not be decoded as a sequence generator's.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    /// The result lacks the named population.
    #[error("the result has no population {0:?}: was it made by the sequence generator?")]
    MissingPopulation(&'static str),
}

fn population(result: &RunResult, name: &'static str) -> Result<u32, DecodeError> {
    result.populations.iter().position(|p| p == name).map(|i| i as u32).ok_or(DecodeError::MissingPopulation(name))
}

/// The WTA dwells of a run, with the readout spikes that fell into each.
///
/// The active node is the one that fired most recently. At a handover the old node may fire in
/// the same step as the new one; the node that was not already active then wins.
pub fn dwells(result: &RunResult) -> Result<Vec<Dwell>, DecodeError> {
    let wta = population(result, names::WTA)?;
    let readout = population(result, names::READOUT)?;
    let mut dwells: Vec<Dwell> = Vec::new();
    let spikes: Vec<_> = result.spikes().copied().collect();
    for step_spikes in spikes.chunk_by(|a, b| a.step == b.step) {
        let step = step_spikes[0].step;
        let active = dwells.last().map(|d| d.node);
        let newcomer = step_spikes.iter().find(|s| s.population == wta && Some(s.neuron) != active);
        if let Some(spike) = newcomer {
            if let Some(current) = dwells.last_mut() {
                current.end = step;
            }
            dwells.push(Dwell { node: spike.neuron, start: step, end: step, readout_spikes: 0, complete: true });
        }
        for spike in step_spikes.iter().filter(|s| s.population == readout) {
            // Only the active node's readout sets the radius; the tails of others are ignored.
            if let Some(current) = dwells.last_mut().filter(|d| d.node == spike.neuron) {
                current.readout_spikes += 1;
            }
        }
    }
    if let Some(last) = dwells.last_mut() {
        last.end = result.summary.steps;
        last.complete = false;
    }
    if let Some(first) = dwells.first_mut() {
        first.complete = false;
    }
    Ok(dwells)
}

/// The node count of a sequence generator's run: the size of its `wta` population, if it has one.
pub fn wta_nodes(result: &RunResult) -> Option<u32> {
    result.populations.iter().position(|p| p == super::names::WTA).map(|i| result.sizes[i])
}

/// Decode a run of an N-node sequence generator. `max_rate` fixes the rate of r = 1 (useful to
/// compare runs); by default it is the largest rate of a complete dwell in this run.
pub fn decode(result: &RunResult, nodes: u32, max_rate: Option<f64>) -> Result<Trajectory, DecodeError> {
    let dwells = dwells(result)?;
    let complete = || dwells.iter().filter(|d| d.complete);
    let max_rate = max_rate.unwrap_or_else(|| complete().map(Dwell::rate).fold(0.0, f64::max));
    let points = dwells
        .iter()
        .map(|d| {
            let phi = TAU * d.node as f64 / nodes as f64;
            let rate = d.rate();
            let r = if max_rate > 0.0 { rate / max_rate } else { 0.0 };
            PolarPoint {
                step_start: d.start,
                step_end: d.end,
                node: d.node,
                phi,
                rate,
                r,
                x: r * phi.cos(),
                y: r * phi.sin(),
            }
        })
        .collect();
    let mut steps = dwells.windows(2).map(|w| (w[1].node + nodes - w[0].node) % nodes);
    let rotation = match (steps.clone().all(|s| s == 1), steps.all(|s| s == nodes - 1)) {
        _ if dwells.len() < 2 => Rotation::Still,
        (true, _) => Rotation::Ascending,
        (_, true) => Rotation::Descending,
        _ => Rotation::Mixed,
    };
    let dwell_per_node = dwell_per_node(&dwells, nodes);
    let mut periods = Vec::new();
    for node in 0..nodes {
        let starts: Vec<u32> = dwells.iter().filter(|d| d.node == node).map(|d| d.start).collect();
        periods.extend(starts.windows(2).map(|w| (w[1] - w[0]) as f64));
    }
    let rotation_period = (!periods.is_empty()).then(|| periods.iter().sum::<f64>() / periods.len() as f64);
    Ok(Trajectory { nodes, dwells, max_rate, points, rotation, dwell_per_node, rotation_period })
}

/// Mean steps per complete dwell of each of `nodes` nodes (`None` for nodes never seen completely).
pub(super) fn dwell_per_node(dwells: &[Dwell], nodes: u32) -> Vec<Option<f64>> {
    (0..nodes)
        .map(|node| {
            let lengths: Vec<f64> =
                dwells.iter().filter(|d| d.complete && d.node == node).map(|d| d.len() as f64).collect();
            (!lengths.is_empty()).then(|| lengths.iter().sum::<f64>() / lengths.len() as f64)
        })
        .collect()
}

impl Trajectory {
    /// The trajectory as CSV: one row per dwell.
    pub fn to_csv(&self) -> String {
        let mut csv = String::from("step_start,step_end,node,phi,rate,r,x,y\n");
        for p in &self.points {
            csv.push_str(&format!(
                "{},{},{},{:.6},{:.6},{:.6},{:.6},{:.6}\n",
                p.step_start, p.step_end, p.node, p.phi, p.rate, p.r, p.x, p.y
            ));
        }
        csv
    }

    /// Mean readout rate per node over its complete dwells.
    pub fn rate_per_node(&self) -> Vec<Option<f64>> {
        (0..self.nodes)
            .map(|node| {
                let (spikes, steps) = self
                    .dwells
                    .iter()
                    .filter(|d| d.complete && d.node == node)
                    .fold((0u64, 0u64), |(s, n), d| (s + d.readout_spikes as u64, n + d.len() as u64));
                (steps > 0).then(|| spikes as f64 / steps as f64)
            })
            .collect()
    }
}
