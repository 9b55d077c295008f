//! The paper's tuning rules: from (N, T_ISI, theta, eps, …) to every weight and decay.

use super::{names, Control, Direction};
use s2_proto::live::SeqGenSpec;
use s2_proto::model::{self, Membrane};
use s2_proto::*;

/// A sequence generator to build: its design (the free parameters of the tuning rules) and the
/// run — steps, the control that makes its stimulus, what to record — with the paper's defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct SeqGenParams {
    /// The free parameters of the tuning rules (N, T_ISI, theta, eps, …).
    pub design: SeqGenSpec,
    /// Steps to run and the control that makes the stimulus.
    pub steps: u32,
    /// Kicks, direction and drive ISIs, from which the stimulus is made.
    pub control: Control,
    /// Record membrane voltages of the WTA.
    pub record_voltages: bool,
}

impl Default for SeqGenParams {
    fn default() -> Self {
        SeqGenParams {
            design: SeqGenSpec {
                nodes: 5,
                t_isi: 10,
                theta: 1.0,
                eps: 0.01,
                alpha_margin: 0.1,
                alpha_gain: 0.99,
                beta_rot: 0.99,
                w_mod: 1,
                readout_threshold_share: 0.125,
                handover_inhibition: true,
            },
            steps: 500,
            control: Control::default(),
            record_voltages: false,
        }
    }
}

/// The free parameters and control as a user gives them — `s2 seqgen`'s flags, the Python
/// package's keyword arguments — with their defaults; [`SeqGenRequest::params`] makes the
/// [`SeqGenParams`].
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SeqGenRequest {
    /// WTA nodes (16).
    pub nodes: u32,
    /// Inter-spike interval of the active node, in steps (10).
    pub t_isi: u32,
    /// WTA threshold (1.0).
    pub theta: f32,
    /// The tuning rules' small constant (0.01).
    pub eps: f32,
    /// Steps to run (2000).
    pub steps: u32,
    /// WTA node kicked at step 0 (0).
    pub kick: u32,
    /// Further kicks as (step, node).
    pub kicks: Vec<(u32, u32)>,
    /// Direction from step 0 (ascending).
    pub direction: Direction,
    /// Direction changes as (step, direction), in step order.
    pub switches: Vec<(u32, Direction)>,
    /// Rotation modulatory ISI, one or per node (20).
    pub speed_isi: Option<PerNeuron<f64>>,
    /// Wanted dwell per node in steps instead of `speed_isi`, met through the tuning curve.
    pub dwell: Option<PerNeuron<f64>>,
    /// Readout modulatory ISI, one or per node (10).
    pub radius_isi: PerNeuron<u32>,
    /// Record WTA membrane voltages.
    pub record_voltages: bool,
    /// The handover inhibition extension (on).
    pub handover_inhibition: bool,
}

impl Default for SeqGenRequest {
    fn default() -> Self {
        SeqGenRequest {
            nodes: 16,
            t_isi: 10,
            theta: 1.0,
            eps: 0.01,
            steps: 2000,
            kick: 0,
            kicks: Vec::new(),
            direction: Direction::Ascending,
            switches: Vec::new(),
            speed_isi: None,
            dwell: None,
            radius_isi: PerNeuron::Scalar(10),
            record_voltages: false,
            handover_inhibition: true,
        }
    }
}

impl SeqGenRequest {
    /// The parameters, the rotation drive at `speed_isi` (20 when neither it nor `dwell` is
    /// given); a wanted `dwell` is not yet met (see [`SeqGenRequest::params`]).
    pub fn base_params(&self) -> SeqGenParams {
        let mut params =
            SeqGenParams { steps: self.steps, record_voltages: self.record_voltages, ..Default::default() };
        params.design.nodes = self.nodes;
        params.design.t_isi = self.t_isi;
        params.design.theta = self.theta;
        params.design.eps = self.eps;
        params.design.handover_inhibition = self.handover_inhibition;
        params.control.kicks = std::iter::once((0, self.kick)).chain(self.kicks.iter().copied()).collect();
        params.control.direction = self.direction;
        params.control.direction_changes = self.switches.clone();
        params.control.radius_isi = self.radius_isi.clone();
        params.control.speed_isi = self.speed_isi.clone().unwrap_or(PerNeuron::Scalar(20.0));
        params
    }

    /// The parameters, a wanted `dwell` turned into rotation ISIs through the design's tuning
    /// curve ([`super::speed_isi_for_dwells`]: one batch run, more for per-node dwells).
    pub fn params(&self) -> Result<SeqGenParams, SeqGenError> {
        let mut params = self.base_params();
        match (&self.speed_isi, &self.dwell) {
            (Some(_), Some(_)) => Err(SeqGenError::Parameter {
                field: "dwell",
                message: "give a rotation ISI or a wanted dwell, not both".into(),
            }),
            (_, Some(dwell)) => {
                params.control.speed_isi = super::speed_isi_for_dwells(&params, dwell)?;
                Ok(params)
            }
            _ => Ok(params),
        }
    }
}

impl SeqGenParams {
    /// The paper's design with `nodes` WTA nodes, run for `steps`.
    pub fn sized(nodes: u32, steps: u32) -> SeqGenParams {
        let mut params = SeqGenParams { steps, ..SeqGenParams::default() };
        params.design.nodes = nodes;
        params
    }
}

/// Every value the tuning rules derive.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Tuning {
    /// T_ref = T_ISI − 1.
    pub t_ref: u32,
    /// w_ii = ceil(theta + eps).
    pub w_self: i64,
    /// alpha_ex > (theta / w_ii)^(1 / (T_ISI − 1)).
    pub alpha_ex: f32,
    /// w_(i≠j) > w_ii·alpha^T / (1 − alpha^T) + w_ii.
    pub w_inh: i64,
    /// Accessory→WTA and kick weight: beats the peak inhibition of a silent node while the
    /// activity moves at its fastest (see [`Tuning::shortest_dwell`]).
    pub w_accessory: i64,
    /// Rotation→own WTA node inhibitory weight (the `handover_inhibition` extension; 0 without
    /// it): silences the old node whatever its own excitation, kick residue included.
    pub w_handover: i64,
    /// The shortest dwell the weights are made for, in steps: that of the fastest rotation drive
    /// of the tuning grid ([`ISI_GRID`](super::ISI_GRID)), less a margin.
    pub shortest_dwell: u32,
    /// Refractory period of the rotation neurons, in steps.
    pub rotation_refractory: u32,
    /// Rotation threshold: steady-state voltage with unity gain, minus eps.
    pub theta_rot: f32,
    /// Readout threshold: its own unity-gain steady state (with `alpha_ex`) times
    /// `readout_threshold_share`.
    pub theta_readout: f32,
}

/// A designed network: the job and the values that made it.
#[derive(Debug, Clone)]
pub struct Design {
    /// The sequence-generator job, stimulus included.
    pub job: Job,
    /// The values the tuning rules derived for it.
    pub tuning: Tuning,
}

/// Why a sequence generator could not be designed, run or decoded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SeqGenError {
    /// A parameter or control value is out of its range.
    #[error("{field}: {message}")]
    Parameter {
        /// Name of the parameter, e.g. `t_isi`.
        field: &'static str,
        /// What is wrong with its value.
        message: String,
    },
    /// A tuning rule needs a weight outside int8.
    #[error("rule {rule} needs weight {value}, outside int8 (-128..=127); lower theta or T_ISI")]
    Int8 {
        /// The rule, as a formula.
        rule: &'static str,
        /// The weight it needs.
        value: f64,
    },
    /// The designed job failed validation.
    #[error("the designed job is invalid: {0}")]
    Invalid(#[from] SpecErrors),
    /// The batch engine of a tuning-curve or fit run could not be built.
    #[error("the batch could not be built: {0}")]
    Engine(#[from] crate::EngineError),
    /// A run's spikes could not be decoded.
    #[error(transparent)]
    Decode(#[from] super::DecodeError),
}

fn parameter(field: &'static str, message: impl Into<String>) -> SeqGenError {
    SeqGenError::Parameter { field, message: message.into() }
}

fn int8(rule: &'static str, value: f64) -> Result<i64, SeqGenError> {
    if value.is_finite() && (-128.0..=127.0).contains(&value) {
        Ok(value as i64)
    } else {
        Err(SeqGenError::Int8 { rule, value })
    }
}

/// Largest T_ISI a design takes.
pub const MAX_T_ISI: u32 = 1000;

/// Most kicks, and most direction changes, a design takes.
pub const MAX_CONTROL_EVENTS: usize = 1024;

impl SeqGenParams {
    fn check(&self) -> Result<(), SeqGenError> {
        if self.design.nodes < 2 {
            return Err(parameter("nodes", format!("a ring needs at least 2 nodes, got {}", self.design.nodes)));
        }
        // Bounded before anything of N is made: the job's eight populations of N neurons (and its
        // steps) must fit the job format's limits anyway.
        let limits = Limits::default();
        if u64::from(self.design.nodes) * 8 > limits.max_neurons {
            let most = limits.max_neurons / 8;
            return Err(parameter(
                "nodes",
                format!("at most {most} nodes (the job's {} neurons), got {}", limits.max_neurons, self.design.nodes),
            ));
        }
        if self.steps > limits.max_steps {
            return Err(parameter("steps", format!("at most {} steps, got {}", limits.max_steps, self.steps)));
        }
        // The tuning rules simulate a few T_ISI per rule: bounded before they run.
        if !(2..=MAX_T_ISI).contains(&self.design.t_isi) {
            return Err(parameter("t_isi", format!("must be in 2..={MAX_T_ISI}, got {}", self.design.t_isi)));
        }
        // Control events are scanned per dwell of a run: bounded, and in step order.
        let control = &self.control;
        for (field, count) in [("kicks", control.kicks.len()), ("switches", control.direction_changes.len())] {
            if count > MAX_CONTROL_EVENTS {
                return Err(parameter(field, format!("at most {MAX_CONTROL_EVENTS} entries, got {count}")));
            }
        }
        if control.direction_changes.windows(2).any(|w| w[0].0 > w[1].0) {
            return Err(parameter("switches", "must be in step order".to_string()));
        }
        if !(self.design.theta > 0.0 && self.design.theta.is_finite()) {
            return Err(parameter("theta", format!("must be > 0, got {}", self.design.theta)));
        }
        if !(self.design.eps > 0.0 && self.design.eps < 1.0) {
            return Err(parameter("eps", format!("must be in (0, 1), got {}", self.design.eps)));
        }
        if !(0.0..1.0).contains(&self.design.alpha_margin) {
            return Err(parameter("alpha_margin", format!("must be in [0, 1), got {}", self.design.alpha_margin)));
        }
        for (field, v) in [("alpha_gain", self.design.alpha_gain), ("beta_rot", self.design.beta_rot)] {
            if !(0.0..1.0).contains(&v) {
                return Err(parameter(field, format!("must be in [0, 1), got {v}")));
            }
        }
        if !(self.design.readout_threshold_share > 0.0 && self.design.readout_threshold_share <= 1.0) {
            return Err(parameter(
                "readout_threshold_share",
                format!("must be in (0, 1], got {}", self.design.readout_threshold_share),
            ));
        }
        if !(1..=127).contains(&self.design.w_mod) {
            return Err(parameter("w_mod", format!("must be in 1..=127, got {}", self.design.w_mod)));
        }
        if let Some(&(step, node)) = self.control.kicks.iter().find(|&&(_, node)| node >= self.design.nodes) {
            return Err(parameter(
                "kicks",
                format!("node {node} (kick at step {step}) is not below N = {}", self.design.nodes),
            ));
        }
        let lengths =
            [("speed_isi", self.control.speed_isi.array_len()), ("radius_isi", self.control.radius_isi.array_len())];
        for (field, len) in lengths {
            if let Some(len) = len.filter(|&len| len != self.design.nodes as usize) {
                return Err(parameter(field, format!("has {len} entries for N = {} nodes", self.design.nodes)));
            }
        }
        for isi in self.control.speed_isi.values() {
            super::check_speed("speed_isi", isi)?;
        }
        for isi in self.control.radius_isi.values() {
            super::check_radius("radius_isi", isi)?;
        }
        Ok(())
    }

    /// Derive every value by the tuning rules; fails naming the rule that int8 cannot meet.
    pub fn tune(&self) -> Result<Tuning, SeqGenError> {
        self.check()?;
        let (theta, eps, t) = (self.design.theta as f64, self.design.eps as f64, self.design.t_isi as f64);
        let w_self = int8("w_ii = ceil(theta + eps)", (theta + eps).ceil())?;
        let bound = (theta / w_self as f64).powf(1.0 / (t - 1.0));
        let alpha_ex = (bound + (1.0 - bound) * self.design.alpha_margin as f64) as f32;
        if alpha_ex as f64 <= bound || alpha_ex >= 1.0 {
            return Err(parameter("alpha_margin", format!("alpha_ex {alpha_ex} does not clear its bound {bound}")));
        }
        let a_t = (alpha_ex as f64).powf(t);
        let w_inh = int8(
            "w_inh > w_ii·alpha^T/(1 − alpha^T) + w_ii",
            (w_self as f64 * a_t / (1.0 - a_t) + w_self as f64 + eps).ceil(),
        )?;
        let theta_rot =
            unity_gain_steady_state(ROTATION_ALPHA_EXC, self.design.beta_rot, self.design.t_isi) - self.design.eps;
        let theta_readout = (unity_gain_steady_state(alpha_ex, self.design.beta_rot, self.design.t_isi)
            - self.design.eps)
            * self.design.readout_threshold_share;
        // A membrane that integrates this slowly nears its threshold (its unity-gain steady
        // state) only after more than the search's 100,000 steps.
        let fastest = fastest_dwell(&self.design, theta_rot).ok_or_else(|| {
            parameter(
                "beta_rot",
                format!(
                    "{}: even the fastest drive (ISI {}) makes no rotation neuron fire within 100000 steps",
                    self.design.beta_rot,
                    super::ISI_GRID.start
                ),
            )
        })?;
        let shortest_dwell = fastest.saturating_sub(DWELL_MARGIN).max(1);
        let inhibition = peak_inhibition(w_inh as f64, alpha_ex as f64, self.design.t_isi, shortest_dwell);
        let (w_accessory, w_handover) =
            self.handover_weights(inhibition, w_self as f64, w_inh as f64, alpha_ex as f64, shortest_dwell)?;
        let rotation_refractory =
            (ROTATION_REFRACTORY * self.design.t_isi).min((self.design.nodes - 1) * shortest_dwell).max(1);
        Ok(Tuning {
            t_ref: self.design.t_isi - 1,
            w_self,
            alpha_ex,
            w_inh,
            w_accessory,
            w_handover,
            shortest_dwell,
            rotation_refractory,
            theta_rot,
            theta_readout,
        })
    }

    /// The accessory (kick) weight and, with `handover_inhibition`, the handover weight. The
    /// kick beats `inhibition` and, on a small ring, what is left of the handover inhibition
    /// its target got when it was last silenced, (N − 1) shortest dwells before; the handover
    /// weight, with the new node's inhibition, brings the old node below threshold even with
    /// the residue of its own kick one shortest dwell before. Each depends on the other: iterated
    /// to their fixed point (or until one leaves int8).
    fn handover_weights(
        &self,
        inhibition: f64,
        w_self: f64,
        w_inh: f64,
        alpha_ex: f64,
        shortest: u32,
    ) -> Result<(i64, i64), SeqGenError> {
        let (theta, eps, t) = (self.design.theta as f64, self.design.eps as f64, self.design.t_isi as f64);
        let since_silenced = alpha_ex.powf(((self.design.nodes - 1) * shortest) as f64);
        let own_excitation = w_self / (1.0 - alpha_ex.powf(t));
        let (mut w_accessory, mut w_handover) = (0, 0);
        for _ in 0..100 {
            let kick = theta + inhibition + w_handover as f64 * since_silenced + eps;
            let accessory = int8("w_acc > theta + peak inhibition of the kicked node", kick.ceil())?;
            let handover = if self.design.handover_inhibition {
                let needed = accessory as f64 * alpha_ex.powf(shortest as f64) + own_excitation - theta - w_inh;
                int8("w_handover > old node's excitation − theta − w_inh", (needed.max(0.0) + eps).ceil())?
            } else {
                0
            };
            if (accessory, handover) == (w_accessory, w_handover) {
                break;
            }
            (w_accessory, w_handover) = (accessory, handover);
        }
        Ok((w_accessory, w_handover))
    }
}

/// Steps taken off the fastest dwell for the weights' worst case (the rotation neuron's charge
/// left from its node's last visit makes a dwell a step or two shorter than from rest).
const DWELL_MARGIN: u32 = 2;

/// The dwell, in steps, of a node whose rotation neuron starts at rest under the fastest drive
/// of the tuning grid: from the node's first spike to its successor's; `None` if the rotation
/// neuron never fires.
fn fastest_dwell(design: &SeqGenSpec, theta_rot: f32) -> Option<u32> {
    let fastest = super::ISI_GRID.start;
    // The gain trace's peak, just after a drive spike, once it has settled.
    let mut gain = 0.0f32;
    let mut peak = 0.0f32;
    for step in 0..100_000u32 {
        let spike = step % fastest == 0;
        gain = model::decay_and_add(design.alpha_gain, gain, if spike { design.w_mod as i32 } else { 0 });
        if spike && gain <= peak {
            break;
        }
        peak = peak.max(gain);
    }
    let membrane = Membrane { theta: theta_rot, beta: design.beta_rot, ..Membrane::of(&Params::default(), 0) };
    let (mut exc, mut v, mut left) = (0.0f32, 0.0f32, 0u32);
    // The node fires at step 0 and every T_ISI; its spike reaches the rotation neuron a step
    // later, and the rotation neuron's spike makes the next node fire a step after it fires.
    for step in 1..100_000u32 {
        exc = model::decay_and_add(ROTATION_ALPHA_EXC, exc, ((step - 1) % design.t_isi == 0) as i32);
        if model::membrane_step(&membrane, false, &mut v, &mut left, model::combine(Model::LifGain, exc, 0.0, peak)) {
            return Some(step + 1);
        }
    }
    None
}

/// The peak inhibition (trace of a silent WTA node) while the activity moves at dwells of
/// `shortest` to `shortest + 2·T_ISI` steps: each node fires at its start and every T_ISI until
/// its successor starts, that step included (the old node's rhythm may meet the handover).
fn peak_inhibition(w_inh: f64, alpha_ex: f64, t_isi: u32, shortest: u32) -> f64 {
    const NODES: u32 = 60;
    (shortest..=shortest + 2 * t_isi)
        .map(|dwell| {
            let now = NODES * dwell;
            let spikes = (0..NODES).flat_map(|node| (node * dwell..=(node + 1) * dwell).step_by(t_isi as usize));
            // A spike at step s is integrated at s + 1 and decays from there.
            w_inh * spikes.filter(|&s| s < now).map(|s| alpha_ex.powi((now - 1 - s) as i32)).sum::<f64>()
        })
        .fold(0.0, f64::max)
}

/// Rotation neurons are refractory for this many T_ISI after they fire — long enough for their
/// node to be silenced and its excitation to fade, so that they do not fire again and re-kick
/// the node they handed over to — but never longer than the shortest time until their node
/// is active again, N − 1 shortest dwells.
const ROTATION_REFRACTORY: u32 = 3;

/// Rotation neurons integrate their node's excitation through a trace with this decay.
const ROTATION_ALPHA_EXC: f32 = 0.9332873;

/// The peak membrane voltage a rotation neuron settles to when its gain trace is held at 1 and
/// it receives one unit of excitation every `t_isi` steps, found by running the model arithmetic
/// (no threshold) until the per-period peak stops changing.
fn unity_gain_steady_state(alpha_exc: f32, beta: f32, t_isi: u32) -> f32 {
    let never = Membrane { theta: f32::INFINITY, beta, ..Membrane::of(&Params::default(), 0) };
    let (mut exc, mut v, mut left) = (0.0f32, 0.0f32, 0u32);
    let mut previous_peak = f32::NAN;
    for period in 0..100_000u32 {
        let mut peak = f32::MIN;
        for k in 0..t_isi {
            exc = model::decay_and_add(alpha_exc, exc, (k == 0) as i32);
            model::membrane_step(&never, false, &mut v, &mut left, model::combine(Model::LifGain, exc, 0.0, 1.0));
            peak = peak.max(v);
        }
        if peak == previous_peak && period > 10 {
            return peak;
        }
        previous_peak = peak;
    }
    previous_peak
}

/// Build the sequence-generator job for `params`.
pub fn design(params: &SeqGenParams) -> Result<Design, SeqGenError> {
    let tuning = params.tune()?;
    let n = params.design.nodes;
    let lif = |theta: f32, beta: f32, refractory: u32, alpha_exc: f32, alpha_other: f32| Params {
        theta: theta.into(),
        beta: beta.into(),
        refractory: refractory.into(),
        alpha_exc: alpha_exc.into(),
        alpha_inh: alpha_other.into(),
        alpha_gain: alpha_other.into(),
        ..Params::default()
    };
    let wta_params = lif(params.design.theta, 0.0, tuning.t_ref, tuning.alpha_ex, tuning.alpha_ex);
    let rotation_params = lif(
        tuning.theta_rot,
        params.design.beta_rot,
        tuning.rotation_refractory,
        ROTATION_ALPHA_EXC,
        params.design.alpha_gain,
    );
    let readout_params =
        lif(tuning.theta_readout, params.design.beta_rot, 0, tuning.alpha_ex, params.design.alpha_gain);
    let neurons = |name: &str, model: Model, params: &Params, voltages: bool| Population {
        name: name.into(),
        size: n,
        model,
        params: params.clone(),
        record: Record { spikes: true, voltages: if voltages { VoltageRecord::All } else { VoltageRecord::None } },
    };
    let source = |name: &str| Population {
        name: name.into(),
        size: n,
        model: Model::SpikeSource,
        params: Params::default(),
        record: Record { spikes: false, voltages: VoltageRecord::None },
    };
    let populations = vec![
        neurons(names::WTA, Model::Lif, &wta_params, params.record_voltages),
        neurons(names::ASCENDING, Model::LifGain, &rotation_params, false),
        neurons(names::DESCENDING, Model::LifGain, &rotation_params, false),
        neurons(names::READOUT, Model::LifGain, &readout_params, false),
        source(names::KICK),
        source(names::ASCENDING_DRIVE),
        source(names::DESCENDING_DRIVE),
        source(names::READOUT_DRIVE),
    ];
    let project = |pre: &str, post: &str, receptor: Receptor, connector: Connector| Projection {
        pre: pre.into(),
        post: post.into(),
        receptor,
        connector,
        weights: WeightFormat::Int8,
    };
    let one_to_one = |weight: i64| Connector::OneToOne(Weighted { weight, delay: 0 });
    let shift = |offset: i64| Connector::RingShift(RingShift { offset, weight: tuning.w_accessory, delay: 0 });
    let mut projections = vec![
        project(names::WTA, names::WTA, Receptor::Exc, one_to_one(tuning.w_self)),
        project(
            names::WTA,
            names::WTA,
            Receptor::Inh,
            Connector::AllToAll(AllToAll { weight: tuning.w_inh, delay: 0, allow_self: false }),
        ),
        project(names::KICK, names::WTA, Receptor::Exc, one_to_one(tuning.w_accessory)),
        project(names::WTA, names::ASCENDING, Receptor::Exc, one_to_one(1)),
        project(names::WTA, names::DESCENDING, Receptor::Exc, one_to_one(1)),
        project(names::WTA, names::READOUT, Receptor::Exc, one_to_one(1)),
        project(names::ASCENDING_DRIVE, names::ASCENDING, Receptor::Gain, one_to_one(params.design.w_mod)),
        project(names::DESCENDING_DRIVE, names::DESCENDING, Receptor::Gain, one_to_one(params.design.w_mod)),
        project(names::READOUT_DRIVE, names::READOUT, Receptor::Gain, one_to_one(params.design.w_mod)),
        project(names::ASCENDING, names::WTA, Receptor::Exc, shift(1)),
        project(names::DESCENDING, names::WTA, Receptor::Exc, shift(-1)),
    ];
    if params.design.handover_inhibition {
        for rotation in [names::ASCENDING, names::DESCENDING] {
            projections.push(project(rotation, names::WTA, Receptor::Inh, one_to_one(tuning.w_handover)));
        }
    }
    let job = Job {
        format: FORMAT_VERSION,
        name: format!("seqgen-n{n}-tisi{}", params.design.t_isi),
        network: Network { populations, projections },
        stimulus: params.control.stimulus(params.steps),
        run: RunSettings { steps: params.steps, batch_steps: 100 },
        placement: Vec::new(),
        currents: Vec::new(),
    };
    validate(&job, &Limits::default())?;
    Ok(Design { job, tuning })
}
