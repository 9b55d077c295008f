//! Live jobs: a job that runs while a robot steers it. Inputs arrive during the run, each for a
//! stated step; outputs (spike batches, the decoded polar state, counters) leave as the run
//! makes them. The semantics (MODEL.md, "Live inputs") make a live run reproducible: the run
//! equals the batch run of [`fold`]`(job, applied inputs)` spike for spike, on every engine.

use crate::job::{Generator, Job, Model, Network, SourceStimulus};
use crate::validate::{validate_stimulus, Limits, SpecError, SpecErrors};
use crate::{NeuronTimes, PerNeuron};
use serde::{Deserialize, Serialize};

/// How a live job runs (the `live` field of a submission).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Live {
    /// Tick period in microseconds (1000 is SpiNNaker2's default); absent: free-running.
    #[serde(default)]
    pub tick_us: Option<u32>,
    /// The job stops with `lease_expired` when its owner sends nothing (an input, or a
    /// `keep_alive`) for this long; the clients keep it with a keep-alive every quarter of it.
    #[serde(default = "default_lease_ms")]
    pub lease_ms: u32,
    /// The design of a sequence-generator job, for high-level [`SeqGenControl`] messages.
    #[serde(default)]
    pub seqgen: Option<SeqGenSpec>,
}

fn default_lease_ms() -> u32 {
    3000
}

impl Default for Live {
    fn default() -> Self {
        Live { tick_us: None, lease_ms: default_lease_ms(), seqgen: None }
    }
}

impl Live {
    /// How often an owner with nothing else to send sends a `keep_alive`: four times a lease,
    /// so that one lost or late message never costs the job.
    pub fn keep_alive_every(&self) -> std::time::Duration {
        std::time::Duration::from_micros(u64::from(self.lease_ms.max(1)) * 250)
    }
}

/// The free parameters a sequence generator is designed with (`s2_engine::seqgen` derives every
/// weight and decay from them; a live job's service, its tuning curves).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct SeqGenSpec {
    /// Number of WTA nodes.
    pub nodes: u32,
    /// Inter-spike interval of the active WTA neuron, in steps (≥ 2).
    pub t_isi: u32,
    /// WTA firing threshold.
    pub theta: f32,
    /// The small constant of the tuning rules.
    pub eps: f32,
    /// Share of the gap between alpha_ex's lower bound and 1 added to the bound.
    pub alpha_margin: f32,
    /// Decay of the rotation and readout gain traces (the paper: 0.99).
    pub alpha_gain: f32,
    /// Membrane decay of rotation and readout neurons (the paper: 0.99).
    pub beta_rot: f32,
    /// Weight of a modulatory spike on the gain channel.
    pub w_mod: i64,
    /// Readout threshold as a share of its unity-gain steady state: below 1 the readout fires
    /// several times per dwell, so its rate resolves the radius finely.
    pub readout_threshold_share: f32,
    /// An extension of the paper's network: each rotation neuron also inhibits its own WTA node
    /// as it hands the activity on, so the old node is silenced whatever the phase of the
    /// handover (without it, dwells shorter than about two T_ISI hand over unreliably).
    #[serde(default = "handover_inhibition_default")]
    pub handover_inhibition: bool,
}

fn handover_inhibition_default() -> bool {
    true
}

/// One message from the robot to a live job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct LiveMessage {
    /// The sender's sequence number, from 0: gaps are counted.
    pub seq: u64,
    /// The step at which the input takes effect; absent: the next step the job runs.
    #[serde(default)]
    pub step: Option<u32>,
    /// The input to apply at that step.
    pub input: LiveInput,
}

/// These neurons of a spike-source population fire at the step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Inject {
    /// Name of the spike-source population.
    pub population: String,
    /// Indices of the neurons that fire, within the population.
    pub neurons: Vec<u32>,
}

/// From the step on, a spike-source population's generators are these (the earlier ones stop
/// before the step). Step fields stay absolute and may not be earlier than the step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SetGenerators {
    /// Name of the spike-source population.
    pub population: String,
    /// The population's new generators; an empty list only stops the earlier ones.
    pub generators: Vec<Generator>,
}

/// What a live input does.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum LiveInput {
    /// These neurons of a spike-source population fire at the step.
    Inject(Inject),
    /// From the step on, a spike-source population's generators are these.
    SetGenerators(SetGenerators),
    /// From the step on, each neuron of a spike-source population fires with probability `p`
    /// per step, drawn from `seed` (its generators become one Poisson generator starting at the
    /// step: a rate without knowing the step the job is at).
    Poisson {
        /// Name of the spike-source population.
        population: String,
        /// Probability of a spike per step, in [0, 1].
        p: f64,
        /// Seed of the draw.
        seed: u64,
    },
    /// Sequence generator: direction, speed and radius; the service turns it into generator
    /// updates through the design's tuning curves.
    SeqGen(SeqGenControl),
    /// Only says the owner is alive (renews the lease).
    KeepAlive,
}

impl LiveInput {
    /// The engine input this is when it applies at `step`: `None` for sequence-generator
    /// control, which needs the design's tuning curves first, and for keep-alives.
    pub fn into_engine_input(self, step: u32) -> Option<EngineInput> {
        match self {
            LiveInput::Inject(inject) => Some(EngineInput::Inject(inject)),
            LiveInput::SetGenerators(set) => Some(EngineInput::SetGenerators(set)),
            LiveInput::Poisson { population, p, seed } => Some(EngineInput::SetGenerators(SetGenerators {
                population,
                generators: vec![Generator::Poisson(crate::Poisson {
                    p: crate::PerNeuron::Scalar(p),
                    seed,
                    start: step,
                    stop: None,
                })],
            })),
            LiveInput::SeqGen(_) | LiveInput::KeepAlive => None,
        }
    }
}

/// High-level control of a sequence generator; what is absent stays as it is.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct SeqGenControl {
    /// Which way the activity moves around the WTA ring.
    #[serde(default)]
    pub direction: Option<SeqGenDirection>,
    /// How fast it moves, through the ISI of the rotation drive.
    #[serde(default)]
    pub speed: Option<Speed>,
    /// Radius of the trajectory, through the ISI of the readout drive.
    #[serde(default)]
    pub radius: Option<Radius>,
}

/// Direction in which a sequence generator's activity moves from node to node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum SeqGenDirection {
    /// The active node hands over to the next higher index, modulo the node count (the ascending drive fires).
    Ascending,
    /// The active node hands over to the next lower index, modulo the node count (the descending drive fires).
    Descending,
    /// Neither rotation drive fires, so the active node stays where it is.
    Hold,
}

/// How fast the activity rotates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Speed {
    /// Modulatory ISI of the rotation drive, in steps.
    Isi(u32),
    /// Wanted dwell time per node, in steps.
    DwellSteps(f64),
}

/// How far from the centre the trajectory runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Radius {
    /// Modulatory ISI of the readout drive, per node or for all.
    Isi(PerNeuron<u32>),
    /// Wanted radius in [0, 1] (1: the largest the design reaches), per node or for all.
    Relative(PerNeuron<f64>),
}

/// A live input at its step, as an engine applies it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Applied {
    /// The step at which the input takes effect.
    pub step: u32,
    /// The input applied at that step.
    pub input: EngineInput,
}

/// The inputs an engine understands (high-level ones are turned into these first).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EngineInput {
    /// These neurons of a spike-source population fire at the step.
    Inject(Inject),
    /// From the step on, a spike-source population's generators are these.
    SetGenerators(SetGenerators),
}

impl EngineInput {
    /// Name of the spike-source population that the input drives.
    pub fn population(&self) -> &str {
        match self {
            EngineInput::Inject(Inject { population, .. })
            | EngineInput::SetGenerators(SetGenerators { population, .. }) => population,
        }
    }
}

/// What a live job counts, published with its status.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct LiveCounters {
    /// Steps run so far.
    pub step: u32,
    /// Inputs applied at their step.
    pub inputs_applied: u64,
    /// Inputs for a step that had already run, or invalid ones: not applied.
    pub inputs_dropped: u64,
    /// Messages missing by sequence number.
    pub input_gaps: u64,
    /// Ticks of a paced run that started only after their slot had passed (more than a tick
    /// period after their time).
    pub late_ticks: u64,
    /// Output publications that could not be sent.
    pub outputs_dropped: u64,
}

/// The decoded state of a sequence generator at a step, published on its own key.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PolarState {
    /// Sequence number of the publication, from 0, so that a subscriber detects loss.
    pub seq: u64,
    /// End (exclusive) of the spike batch the state was decoded from, in steps.
    pub step: u32,
    /// The active WTA node.
    pub node: u32,
    /// Its angle, 2π·node/N.
    pub phi: f64,
    /// Its radius in [0, 1]: the active node's readout rate over the design's largest.
    pub r: f64,
}

/// Check an engine input against the network and its step.
pub fn check(network: &Network, applied: &Applied, limits: &Limits) -> Result<(), SpecErrors> {
    let (population, generators) = match &applied.input {
        EngineInput::Inject(Inject { population, neurons }) => (
            population,
            vec![Generator::Times(
                neurons.iter().map(|&neuron| NeuronTimes { neuron, steps: vec![applied.step] }).collect(),
            )],
        ),
        EngineInput::SetGenerators(SetGenerators { population, generators }) => (population, generators.clone()),
    };
    validate_stimulus(
        network,
        &[SourceStimulus { population: population.clone(), generators: generators.clone() }],
        limits,
    )
    .map_err(|SpecErrors { errors, more }| SpecErrors {
        errors: errors
            .into_iter()
            .map(|e| SpecError { path: e.path.replacen("stimulus[0]", "input", 1), problem: e.problem })
            .collect(),
        more,
    })?;
    let mut early = SpecErrors::default();
    let too_early =
        generators.iter().enumerate().filter(|(_, g)| first_step(g).is_some_and(|first| first < applied.step)).map(
            |(k, g)| SpecError {
                path: format!("input.generators[{k}]"),
                problem: crate::Problem::BeforeUpdate { first: first_step(g).unwrap_or(0), step: applied.step },
            },
        );
    too_early.for_each(|e| early.push(e));
    if early.is_empty() {
        Ok(())
    } else {
        Err(early)
    }
}

/// The earliest step a generator may fire at.
fn first_step(generator: &Generator) -> Option<u32> {
    match generator {
        Generator::Times(list) => list.iter().flat_map(|nt| nt.steps.iter().copied()).min(),
        Generator::Periodic(p) => Some(p.start),
        Generator::Schedule(segments) => segments.iter().map(|s| s.from).min(),
        Generator::Poisson(p) => Some(p.start),
        Generator::PoissonRefractory(r) => Some(r.start),
    }
}

/// `generator` restricted to steps before `until`; `None` when nothing is left.
fn cut(generator: &Generator, until: u32) -> Option<Generator> {
    let stop = |stop: Option<u32>| Some(stop.map_or(until, |s| s.min(until)));
    match generator {
        Generator::Times(list) => {
            let kept: Vec<NeuronTimes> = list
                .iter()
                .map(|nt| NeuronTimes {
                    neuron: nt.neuron,
                    steps: nt.steps.iter().copied().filter(|&s| s < until).collect(),
                })
                .filter(|nt| !nt.steps.is_empty())
                .collect();
            (!kept.is_empty()).then_some(Generator::Times(kept))
        }
        Generator::Periodic(p) if p.start < until => {
            Some(Generator::Periodic(crate::Periodic { stop: stop(p.stop), ..p.clone() }))
        }
        Generator::Schedule(segments) => {
            let kept: Vec<crate::Segment> = segments
                .iter()
                .filter(|s| s.from < until)
                .map(|s| crate::Segment { to: s.to.min(until), ..s.clone() })
                .collect();
            (!kept.is_empty()).then_some(Generator::Schedule(kept))
        }
        Generator::Poisson(p) if p.start < until => {
            Some(Generator::Poisson(crate::Poisson { stop: stop(p.stop), ..p.clone() }))
        }
        // Its dead times follow its own spikes, all before `until`: cut, it fires as it did.
        Generator::PoissonRefractory(r) if r.start < until => {
            Some(Generator::PoissonRefractory(crate::PoissonRefractory { stop: stop(r.stop), ..r.clone() }))
        }
        Generator::Periodic(_) | Generator::Poisson(_) | Generator::PoissonRefractory(_) => None,
    }
}

/// The batch job whose run equals a live run of `job` with `applied` inputs (in the order they
/// were applied): generator updates cut the population's earlier generators at their step and
/// add the new ones; injections become `times` generators that no update cuts.
pub fn fold(job: &Job, applied: &[Applied]) -> Job {
    let mut folded = job.clone();
    let mut injected: Vec<SourceStimulus> = Vec::new();
    for Applied { step, input } in applied {
        match input {
            EngineInput::SetGenerators(SetGenerators { population, generators }) => {
                for stimulus in folded.stimulus.iter_mut().filter(|s| &s.population == population) {
                    stimulus.generators = stimulus.generators.iter().filter_map(|g| cut(g, *step)).collect();
                }
                folded.stimulus.push(SourceStimulus { population: population.clone(), generators: generators.clone() });
            }
            EngineInput::Inject(Inject { population, neurons }) => injected.push(SourceStimulus {
                population: population.clone(),
                generators: vec![Generator::Times(
                    neurons.iter().map(|&neuron| NeuronTimes { neuron, steps: vec![*step] }).collect(),
                )],
            }),
        }
    }
    folded.stimulus.retain(|s| !s.generators.is_empty());
    folded.stimulus.extend(injected);
    folded
}

/// Whether `name` is a spike-source population of `network` (the only kind inputs may drive).
pub fn is_source(network: &Network, name: &str) -> bool {
    network.populations.iter().any(|p| p.name == name && p.model == Model::SpikeSource)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_messages_numbers_are_whole_numbers_however_json_writes_them_and_postcard_keeps_them() {
        let read = |text: &str| crate::codec::from_json::<LiveMessage>(text);
        let message = read(r#"{"seq": 3.0, "step": 7.0, "input": "keep_alive"}"#).unwrap();
        assert_eq!((message.seq, message.step), (3, Some(7)));
        assert_eq!(read(r#"{"seq": 3, "input": "keep_alive"}"#).unwrap().step, None);
        for bad in [
            r#"{"seq": 3.5, "input": "keep_alive"}"#,
            r#"{"seq": -1, "input": "keep_alive"}"#,
            r#"{"seq": 1e30, "input": "keep_alive"}"#,
            r#"{"seq": 0, "step": 4294967296, "input": "keep_alive"}"#,
        ] {
            assert!(read(bad).is_err(), "{bad}");
        }
        let bytes = crate::codec::to_postcard(&message);
        assert_eq!(crate::codec::from_postcard::<LiveMessage>(&bytes).unwrap(), message);
    }
    use crate::{Periodic, Poisson, Segment};

    #[test]
    fn a_poisson_input_starts_its_generator_at_the_step_it_applies_and_passes_the_check() {
        let job: Job = crate::codec::job_from_json(include_str!("../../examples/relay.json")).unwrap();
        let input = LiveInput::Poisson { population: "input".into(), p: 0.25, seed: 9 };
        let engine = input.into_engine_input(17).unwrap();
        let expected = Generator::Poisson(Poisson { p: 0.25.into(), seed: 9, start: 17, stop: None });
        assert_eq!(
            engine,
            EngineInput::SetGenerators(SetGenerators { population: "input".into(), generators: vec![expected] })
        );
        check(&job.network, &Applied { step: 17, input: engine }, &Limits::default()).unwrap();
        let wrong = LiveInput::Poisson { population: "input".into(), p: 1.5, seed: 9 }.into_engine_input(3).unwrap();
        assert!(check(&job.network, &Applied { step: 3, input: wrong }, &Limits::default()).is_err());
    }

    #[test]
    fn cutting_keeps_only_earlier_spikes_and_drops_what_would_start_later() {
        let periodic = Generator::Periodic(Periodic { isi: 5.into(), phase: 0.into(), start: 10, stop: None });
        assert_eq!(
            cut(&periodic, 30),
            Some(Generator::Periodic(Periodic { isi: 5.into(), phase: 0.into(), start: 10, stop: Some(30) }))
        );
        assert_eq!(cut(&periodic, 10), None);
        let schedule = Generator::Schedule(vec![
            Segment { from: 0, to: 20, isi: 2.into(), phase: 0.into() },
            Segment { from: 20, to: 40, isi: 3.into(), phase: 0.into() },
        ]);
        assert_eq!(
            cut(&schedule, 25),
            Some(Generator::Schedule(vec![
                Segment { from: 0, to: 20, isi: 2.into(), phase: 0.into() },
                Segment { from: 20, to: 25, isi: 3.into(), phase: 0.into() },
            ]))
        );
        let times = Generator::Times(vec![NeuronTimes { neuron: 0, steps: vec![3, 9] }]);
        assert_eq!(cut(&times, 5), Some(Generator::Times(vec![NeuronTimes { neuron: 0, steps: vec![3] }])));
        let poisson = Generator::Poisson(Poisson { p: 0.5.into(), seed: 1, start: 0, stop: Some(100) });
        assert!(matches!(cut(&poisson, 50), Some(Generator::Poisson(Poisson { stop: Some(50), .. }))));
    }
}
