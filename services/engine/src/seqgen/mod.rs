//! The spiking sequence generator of Nourse & Quinn: a winner-take-all (WTA) ring of LIF neurons
//! with ascending and descending rotation populations and a readout population of gain neurons.
//!
//! [`design`] derives every weight and decay from a few free parameters by the paper's tuning
//! rules ([`Tuning`]); [`Control`] turns kick, direction, speed and radius into a procedural
//! stimulus. The output is an ordinary [`Job`](s2_proto::Job) with structured connectors, so it scales to large N.
//!
//! Choices the paper leaves open (it omits its connectivity figure), each made so that the
//! behaviours its figures show hold, and each checked by the tests of this module:
//! - WTA neurons have no membrane memory (`beta = 0`) and no bias: V is the synaptic drive, so the
//!   tuning rules, written for the traces, hold exactly for V.
//! - The inhibitory trace decays with the same `alpha_ex` as the excitatory one; the global
//!   inhibition bound of the paper is derived under that assumption.
//! - `alpha_ex` is the paper's lower bound plus `alpha_margin` of the gap from the bound to 1,
//!   so that it clears the strict inequality for every T_ISI.
//! - Accessory→WTA weight (and the kick weight) `w_acc` is the paper's rule — it "overcomes the
//!   inhibition experienced by the target neuron" — computed for the inhibition a silent node
//!   really sees: not only the steady train of one active node (`w_inh / (1 − alpha_ex^T_ISI)`,
//!   too little: a kick landing just after a handover failed, and the dwell alternated between
//!   one and two rotation refractory periods) but the trains of the last nodes while the
//!   activity moves at its fastest dwell, the old node's rhythm meeting the handover included.
//!   The fastest dwell is that of the fastest drive of the tuning grid (ISI 5) from rest, less
//!   two steps.
//! - **Handover inhibition** (`handover_inhibition`, on by default; an extension of the paper's
//!   network): each rotation neuron also inhibits its own WTA node with `w_handover`, enough to
//!   silence it with its kick's residue, whatever the phase of the handover. Without it, dwells
//!   shorter than about two T_ISI hand over unreliably (the old node fires once more, or both
//!   die when their spikes meet): at T_ISI 20 the drives of ISI 6 to 45 are not clean. With it
//!   every drive of the grid 5..49 is clean at T_ISI 5, 10 and 20 and the dwell is strictly
//!   monotonic in the ISI; the paper's other behaviours (one active node, direction by drive,
//!   per-node speed, stop then reverse, readout independence) are unchanged and tested.
//! - Rotation neurons take WTA excitation with weight 1 through a trace decaying with
//!   `alpha_ex`, and modulatory spikes on their gain channel with weight `w_mod`. Their threshold
//!   is the paper's: the unity-gain steady state minus eps. They are refractory for 3·T_ISI
//!   after firing (but at most N − 1 fastest dwells, so that they are ready when their node
//!   comes round again): without that, charge left on a 0.99 membrane makes a rotation neuron
//!   fire again after its node was silenced, re-kick the node it handed over to, and two nodes
//!   end up active.
//! - Readout neurons are like rotation neurons without the refractory period, with the threshold
//!   scaled by `readout_threshold_share` (1/8): they fire several times per dwell, so the rate
//!   resolves the radius finely. Only the active node's readout counts towards the radius.
//!
//! Measured with `s2 seqgen tune` and pinned by the tests: over the paper's grid of drive ISIs
//! 5..49 the rotation is clean and the dwell strictly monotonic at T_ISI 5, 10 and 20 (N = 5, 16;
//! 64 at T_ISI 10), from 12, 11 and 6 steps to 82, 79 and 73 (N = 16, after the gain traces'
//! warm-up). The curve is closer to a line than to the paper's "roughly exponential":
//! `offset + scale·e^(rate·isi)` fits within 2.0 %, 1.6 % and 5.3 % RMS with rates of
//! 0.002–0.004 per ISI step, a pure exponential leaves 12–24 % ([`dwell_shape`]).
//!
//! Speed to a wanted dwell: [`speed_for_dwell`] interpolates the curve to a quarter step of ISI,
//! and a fractional ISI is driven as four trains whose intervals alternate ([`drive_trains`]);
//! [`speeds_for_dwells`] corrects per-node ISIs by runs of the design, since a node's dwell
//! moves with its neighbours' speeds. Wanted dwells are met within 5 % (tested per node over the
//! range at T_ISI 5, 10, 20, and live), or refused with what is reachable.
//!
//! When the drive switches direction, the waiting node's two rotation neurons can both fire near
//! the turn: the reversal may make one extra handover before it runs cleanly the other way.

mod decode;
mod live;
mod tune;
mod tuning;

#[cfg(test)]
mod tests;

pub use decode::{decode, dwells, wta_nodes, DecodeError, Dwell, PolarPoint, Rotation, Trajectory};
pub use live::{LiveControl, PolarDecoder};
pub use tune::{
    dwell_shape, fit, speed_for_dwell, speed_isi_for_dwells, speeds_for_dwells, tuning_curves, warmup_steps,
    CurvePoint, DwellShape, Fit, Shape, ISI_GRID,
};
pub use tuning::{design, Design, SeqGenError, SeqGenParams, SeqGenRequest, Tuning, MAX_CONTROL_EVENTS, MAX_T_ISI};

use s2_proto::{Generator, NeuronTimes, PerNeuron, Periodic, Segment, SourceStimulus};

/// Names of the populations of a designed network.
pub mod names {
    /// The winner-take-all ring: N LIF neurons, one per node, with self-excitation and
    /// mutual inhibition.
    pub const WTA: &str = "wta";
    /// Rotation neurons, one per node, that hand the activity from node i to node i + 1
    /// while their gain drive fires.
    pub const ASCENDING: &str = "ascending";
    /// Rotation neurons, one per node, that hand the activity from node i to node i − 1
    /// while their gain drive fires.
    pub const DESCENDING: &str = "descending";
    /// Gain neurons, one per node, whose rate during their node's dwell gives the radius.
    pub const READOUT: &str = "readout";
    /// Spike source, one neuron per node, whose spike makes that WTA node fire and take over.
    pub const KICK: &str = "kick";
    /// Spike source of the ascending neurons' gain input; its ISI sets the speed.
    pub const ASCENDING_DRIVE: &str = "ascending_drive";
    /// Spike source of the descending neurons' gain input; its ISI sets the speed.
    pub const DESCENDING_DRIVE: &str = "descending_drive";
    /// Spike source of the readout neurons' gain input; its ISI sets the radius.
    pub const READOUT_DRIVE: &str = "readout_drive";
}

/// Direction of rotation: which rotation population is driven.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    /// Active node index increases.
    #[serde(alias = "asc")]
    Ascending,
    /// Active node index decreases.
    #[serde(alias = "desc")]
    Descending,
    /// Neither rotation population is driven: the active node holds.
    Hold,
}

/// The run-time control of a sequence generator, turned into procedural stimulus.
#[derive(Debug, Clone, PartialEq)]
pub struct Control {
    /// Kicks as (step, WTA node): each makes that node fire and take over the activity.
    pub kicks: Vec<(u32, u32)>,
    /// Direction from step 0, then changes at the given steps (ascending step order).
    pub direction: Direction,
    /// Changes of direction as (step, new direction), in ascending step order.
    pub direction_changes: Vec<(u32, Direction)>,
    /// Modulatory ISI of the rotation populations per node (speed), in steps, to a quarter
    /// step ([`drive_trains`]): smaller is faster.
    pub speed_isi: PerNeuron<f64>,
    /// Modulatory ISI of the readout population per node (radius): smaller is larger.
    pub radius_isi: PerNeuron<u32>,
}

impl Default for Control {
    fn default() -> Self {
        Control {
            kicks: vec![(0, 0)],
            direction: Direction::Ascending,
            direction_changes: Vec::new(),
            speed_isi: PerNeuron::Scalar(20.0),
            radius_isi: PerNeuron::Scalar(10),
        }
    }
}

impl Control {
    /// The direction in force at `step`.
    pub fn direction_at(&self, step: u32) -> Direction {
        self.direction_changes.iter().take_while(|&&(at, _)| at <= step).last().map_or(self.direction, |&(_, d)| d)
    }

    /// The stimulus of the four source populations for a run of `steps`.
    pub fn stimulus(&self, steps: u32) -> Vec<SourceStimulus> {
        let mut spans: Vec<(u32, u32, Direction)> = Vec::new();
        let mut from = 0;
        let mut current = self.direction;
        for &(at, next) in &self.direction_changes {
            let at = at.min(steps);
            if at > from {
                spans.push((from, at, current));
            }
            from = from.max(at);
            current = next;
        }
        if steps > from {
            spans.push((from, steps, current));
        }
        let trains = drive_trains(&self.speed_isi);
        let drive = |wanted: Direction| -> Vec<Generator> {
            let spans: Vec<_> = spans.iter().filter(|&&(_, _, d)| d == wanted).collect();
            trains
                .iter()
                .map(|(isi, phase)| {
                    let segment = |&&(from, to, _): &&(u32, u32, Direction)| Segment {
                        from,
                        to,
                        isi: isi.clone(),
                        phase: phase.clone(),
                    };
                    Generator::Schedule(spans.iter().map(segment).collect())
                })
                .collect()
        };
        vec![
            SourceStimulus {
                population: names::KICK.into(),
                generators: vec![Generator::Times(
                    self.kicks.iter().map(|&(step, node)| NeuronTimes { neuron: node, steps: vec![step] }).collect(),
                )],
            },
            SourceStimulus { population: names::ASCENDING_DRIVE.into(), generators: drive(Direction::Ascending) },
            SourceStimulus { population: names::DESCENDING_DRIVE.into(), generators: drive(Direction::Descending) },
            SourceStimulus {
                population: names::READOUT_DRIVE.into(),
                generators: vec![Generator::Periodic(Periodic {
                    isi: self.radius_isi.clone(),
                    phase: PerNeuron::Scalar(0),
                    start: 0,
                    stop: None,
                })],
            },
        ]
    }
}

/// The spike trains (ISI, phase per node) whose union has the mean interval `isi` of each node,
/// to a quarter step: one train where every ISI is whole; otherwise four of period 4·isi offset
/// by a quarter period each, so that the intervals alternate (6, 7, 6, 7 for 6.5) — the gain
/// trace (alpha 0.99) averages them into a gain between its whole neighbours'. ISIs are at
/// least one step.
pub fn drive_trains(isi: &PerNeuron<f64>) -> Vec<(PerNeuron<u32>, PerNeuron<u32>)> {
    let quarters = |x: f64| (quarter_step(x) * 4.0).max(4.0) as u32;
    let each = |f: &dyn Fn(u32) -> u32| match isi {
        PerNeuron::Scalar(x) => PerNeuron::Scalar(f(quarters(*x))),
        PerNeuron::Each(xs) => PerNeuron::Each(xs.iter().map(|&x| f(quarters(x))).collect()),
    };
    if isi.values().all(|x| quarters(x) % 4 == 0) {
        return vec![(each(&|q| q / 4), PerNeuron::Scalar(0))];
    }
    (0..4).map(|k| (each(&|q| q), each(&|q| k * q / 4))).collect()
}

/// `isi` to the nearest quarter step, the resolution of [`drive_trains`].
pub(crate) fn quarter_step(isi: f64) -> f64 {
    (isi * 4.0).round() / 4.0
}

/// Slowest drive a design takes, in steps between spikes: one spike in that many steps gives
/// its population no gain a run could show.
pub const MAX_DRIVE_ISI: u32 = 100_000;

/// Refuses a rotation-drive ISI faster than the fastest of the tuning grid, which the weights
/// are made for, or slower than [`MAX_DRIVE_ISI`] (`field` names where it came from).
pub(crate) fn check_speed(field: &'static str, isi: f64) -> Result<(), SeqGenError> {
    let fastest = ISI_GRID.start as f64;
    let message = if !(isi.is_finite() && isi >= fastest) {
        format!("ISI {isi} is faster than the fastest drive the weights are made for (ISI {fastest})")
    } else if isi > MAX_DRIVE_ISI as f64 {
        format!("ISI {isi} is slower than the slowest drive a design takes (ISI {MAX_DRIVE_ISI})")
    } else {
        return Ok(());
    };
    Err(SeqGenError::Parameter { field, message })
}

/// Refuses a readout-drive ISI outside 1..=[`MAX_DRIVE_ISI`] (`field` names where it came from).
pub(crate) fn check_radius(field: &'static str, isi: u32) -> Result<(), SeqGenError> {
    if (1..=MAX_DRIVE_ISI).contains(&isi) {
        return Ok(());
    }
    Err(SeqGenError::Parameter { field, message: format!("ISI {isi} is outside 1..={MAX_DRIVE_ISI}") })
}
