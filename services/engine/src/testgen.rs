//! Random valid jobs for property tests, here and in other crates (feature `testgen`).
//!
//! A job is a pure function of a `u64` seed and a [`Shape`], so a failing case is reproduced
//! from the seed proptest prints. Every model, connector, generator and recording choice occurs.

use proptest::prelude::*;
use s2_proto::live::{Applied, EngineInput, Inject, SetGenerators};
use s2_proto::model::{mix64, Param, MAX_DELAY};
use s2_proto::*;

/// `size` lif neurons that fire at every step (bias over threshold, no refractory time) for
/// `steps` steps in batches of `batch_steps`, their spikes recorded when `record`: a runaway job,
/// which only its service's limits stop.
pub fn always_firing(size: u32, steps: u32, batch_steps: u32, record: bool) -> Job {
    let text = format!(
        r#"{{"format":1,"name":"runaway","network":{{"populations":[{{"name":"p","size":{size},"model":"lif",
        "params":{{"theta":1.0,"beta":0.0,"bias":2.0,"refractory":0}},"record":{{"spikes":{record}}}}}]}},
        "run":{{"steps":{steps},"batch_steps":{batch_steps}}}}}"#
    );
    codec::job_from_json(&text).expect("the runaway job is valid JSON")
}

/// Parameters under which a population of `model` is busy (its neurons driven by their bias
/// to fire every few steps), only those the model reads: for cost figures of every model.
pub fn busy_params(model: Model) -> Params {
    match model {
        // Izhikevich's regular spiking under a constant current.
        Model::Izhikevich => Params { bias: 10.0.into(), v_init: (-65.0).into(), ..Params::default() },
        Model::SpikeSource => Params::default(),
        // py-spinnaker2's Max-Cut example: its noise alone makes it fire about one step in four.
        Model::QuboNeuron => Params { theta: 0.15.into(), beta: 0.5.into(), seed: 7, ..Params::default() },
        _ => {
            let mut params = Params { theta: 1.0.into(), beta: 0.875.into(), bias: 0.25.into(), ..Params::default() };
            if model == Model::Alif {
                params.alpha_adapt = 0.9.into();
                params.adapt_increment = 0.25.into();
            }
            if model == Model::LifProb {
                params.firing_prob = 0.5.into();
            }
            params
        }
    }
}

/// Bounds on the size of generated jobs.
#[derive(Debug, Clone, Copy)]
pub struct Shape {
    /// A job has 1 to this many populations.
    pub max_populations: usize,
    /// A population has 1 to this many neurons.
    pub max_size: u32,
    /// A job has 0 to this many projections.
    pub max_projections: usize,
    /// A run has 1 to this many steps.
    pub max_steps: u32,
}

impl Default for Shape {
    fn default() -> Self {
        Shape { max_populations: 5, max_size: 12, max_projections: 7, max_steps: 80 }
    }
}

/// Proptest strategy: random valid jobs of `shape`.
pub fn jobs(shape: Shape) -> impl Strategy<Value = Job> {
    any::<u64>().prop_map(move |seed| random_job(seed, shape))
}

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix64(self.0)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n.max(1)
    }
    fn range(&mut self, lo: i64, hi: i64) -> i64 {
        lo + self.below((hi - lo + 1) as u64) as i64
    }
    fn chance(&mut self, percent: u64) -> bool {
        self.below(100) < percent
    }
    fn float(&mut self, lo: f32, hi: f32) -> f32 {
        let unit = (self.next() >> 40) as f32 / (1u64 << 24) as f32;
        lo + (hi - lo) * unit
    }
    fn per_neuron_f32(&mut self, size: u32, lo: f32, hi: f32) -> PerNeuron<f32> {
        if self.chance(50) {
            PerNeuron::Scalar(self.float(lo, hi))
        } else {
            PerNeuron::Each((0..size).map(|_| self.float(lo, hi)).collect())
        }
    }
    fn per_neuron_u32(&mut self, size: u32, hi: u32) -> PerNeuron<u32> {
        if self.chance(50) {
            PerNeuron::Scalar(self.below(hi as u64 + 1) as u32)
        } else {
            PerNeuron::Each((0..size).map(|_| self.below(hi as u64 + 1) as u32).collect())
        }
    }
    fn weight(&mut self, format: WeightFormat) -> i64 {
        let m = format.magnitude() as i64;
        if self.chance(15) {
            self.range(-m, m - 1)
        } else if format == WeightFormat::Int21 && self.chance(40) {
            self.range(-300, 300)
        } else {
            self.range(-6, 8)
        }
    }
    fn delay(&mut self) -> u32 {
        self.below(MAX_DELAY as u64 + 1) as u32
    }
}

/// The job of `seed`.
pub fn random_job(seed: u64, shape: Shape) -> Job {
    let mut rng = Rng(seed);
    let steps = 1 + rng.below(shape.max_steps as u64) as u32;
    let count = 1 + rng.below(shape.max_populations as u64) as usize;
    let mut populations: Vec<Population> = (0..count)
        .map(|i| {
            let size = 1 + rng.below(shape.max_size as u64) as u32;
            let model = Model::ALL[rng.below(Model::ALL.len() as u64) as usize];
            let params = random_params(&mut rng, model, size);
            let voltages = match (model, rng.below(3)) {
                (Model::SpikeSource, _) | (_, 0) => VoltageRecord::None,
                (_, 1) => VoltageRecord::All,
                _ => VoltageRecord::Neurons((0..size).filter(|_| rng.chance(40)).collect()),
            };
            Population {
                name: format!("p{i}"),
                size,
                model,
                params,
                record: Record { spikes: rng.chance(85), voltages },
            }
        })
        .collect();
    // At least one neuron population, so that there is something to integrate.
    if populations.iter().all(|p| p.model == Model::SpikeSource) {
        populations[0].model = Model::Lif;
    }
    let targets: Vec<usize> = (0..count).filter(|&i| populations[i].model != Model::SpikeSource).collect();

    let mut projections = Vec::new();
    for _ in 0..rng.below(shape.max_projections as u64 + 1) {
        let pre = rng.below(count as u64) as usize;
        let post = targets[rng.below(targets.len() as u64) as usize];
        let receptors = populations[post].model.receptors();
        let receptor = receptors[rng.below(receptors.len() as u64) as usize];
        let (n_pre, n_post) = (populations[pre].size, populations[post].size);
        let weights = if rng.chance(20) { WeightFormat::Int21 } else { WeightFormat::Int8 };
        let connector = match rng.below(4) {
            0 if n_pre == n_post => Connector::OneToOne(Weighted { weight: rng.weight(weights), delay: rng.delay() }),
            1 if n_pre == n_post => Connector::RingShift(RingShift {
                offset: rng.range(-20, 20),
                weight: rng.weight(weights),
                delay: rng.delay(),
            }),
            0..=2 => Connector::AllToAll(AllToAll {
                weight: if weights == WeightFormat::Int21 && rng.chance(30) {
                    rng.range(-5000, 5000)
                } else {
                    rng.range(-3, 3)
                },
                delay: rng.delay(),
                allow_self: rng.chance(50),
            }),
            _ => Connector::List(
                (0..rng.below(3 * n_pre as u64 + 1))
                    .map(|_| Synapse {
                        pre: rng.below(n_pre as u64) as u32,
                        post: rng.below(n_post as u64) as u32,
                        weight: rng.weight(weights),
                        delay: rng.delay(),
                    })
                    .collect(),
            ),
        };
        projections.push(Projection {
            pre: populations[pre].name.clone(),
            post: populations[post].name.clone(),
            receptor,
            connector,
            weights,
        });
    }

    let network = Network { populations, projections };
    let stimulus = stimulus_with(&mut rng, &network, steps);
    // Some populations placed at fewer neurons per PE (at most 8 PEs each, so a job fits a chip).
    let placement = network
        .populations
        .iter()
        .filter_map(|p| {
            let fewest = p.size.div_ceil(8);
            rng.chance(25).then(|| Placement {
                population: p.name.clone(),
                max_neurons_per_pe: (fewest + rng.below(p.size as u64) as u32).min(MAX_NEURONS_PER_PE),
            })
        })
        .collect();
    let batch_steps = 1 + rng.below(20) as u32;
    let currents = random_currents(&mut rng, &network, steps);
    Job {
        format: FORMAT_VERSION,
        name: format!("random-{seed:016x}"),
        network,
        stimulus,
        run: RunSettings { steps, batch_steps },
        placement,
        currents,
    }
}

/// Injected currents into some populations of a model with a bias: each kind of source, into
/// every neuron or a few, on and off within the run, the Izhikevich cells' in their own units.
fn random_currents(rng: &mut Rng, network: &Network, steps: u32) -> Vec<CurrentInjection> {
    let mut currents = Vec::new();
    for pop in &network.populations {
        if !pop.model.definition().params.contains(&Param::Bias) || !rng.chance(35) {
            continue;
        }
        let scale = if pop.model == Model::Izhikevich { 20.0 } else { 1.0 };
        for _ in 0..=rng.below(2) {
            let neurons = rng.chance(50).then(|| (0..pop.size).filter(|_| rng.chance(50)).collect());
            let start = rng.below(steps as u64) as u32;
            let stop = rng.chance(60).then(|| start + rng.below(steps as u64 + 1) as u32);
            let source = match rng.below(3) {
                0 => {
                    let mut step = 0;
                    let changes = (0..=rng.below(4))
                        .map(|_| {
                            step += rng.below(steps as u64 / 2 + 2) as u32;
                            let change = CurrentChange { step, amplitude: scale * rng.float(-0.3, 0.6) };
                            step += 1;
                            change
                        })
                        .collect();
                    CurrentSource::Steps(changes)
                }
                1 => CurrentSource::Sine(SineCurrent {
                    amplitude: scale * rng.float(0.0, 0.5),
                    offset: scale * rng.float(-0.2, 0.3),
                    frequency: rng.next() as u32 >> rng.below(8),
                    phase: rng.next() as u32,
                    start,
                    stop,
                }),
                _ => CurrentSource::Noise(NoiseCurrent {
                    mean: scale * rng.float(-0.1, 0.4),
                    stdev: scale * rng.float(0.0, 0.3),
                    seed: rng.next(),
                    interval: 1 + rng.below(5) as u32,
                    start,
                    stop,
                }),
            };
            currents.push(CurrentInjection { population: pop.name.clone(), neurons, source });
        }
    }
    currents
}

/// Random parameters of a population of `model`: only those it reads, every reset mode, often
/// no leak, and half the populations sharing every parameter (engines have a separate path for
/// that).
fn random_params(rng: &mut Rng, model: Model, size: u32) -> Params {
    let uniform = rng.chance(50);
    let size = if uniform { 1 } else { size };
    let f32s = |rng: &mut Rng, lo: f32, hi: f32| {
        let values = rng.per_neuron_f32(size, lo, hi);
        if uniform {
            PerNeuron::Scalar(values.get(0))
        } else {
            values
        }
    };
    let definition = model.definition();
    let mut params = Params::default();
    for param in definition.params {
        match param {
            Param::Theta => params.theta = f32s(rng, 0.05, 3.0),
            // No leak (1) is its own case: exact threshold hits, a membrane that only integrates.
            Param::Beta => params.beta = if rng.chance(20) { PerNeuron::Scalar(1.0) } else { f32s(rng, 0.0, 0.99) },
            // Bias and initial V are often exactly 0: neurons then come to rest, a state the
            // fast engine treats specially.
            Param::Bias => params.bias = if rng.chance(40) { PerNeuron::Scalar(0.0) } else { f32s(rng, -0.3, 0.6) },
            Param::Refractory => {
                let values = rng.per_neuron_u32(size, 4);
                params.refractory = if uniform { PerNeuron::Scalar(values.get(0)) } else { values };
            }
            // A decay of 0 is a delta synapse.
            Param::AlphaExc => {
                params.alpha_exc = if rng.chance(20) { PerNeuron::Scalar(0.0) } else { f32s(rng, 0.0, 0.99) }
            }
            Param::AlphaInh => params.alpha_inh = f32s(rng, 0.0, 0.99),
            Param::AlphaGain => params.alpha_gain = f32s(rng, 0.0, 0.99),
            Param::VReset => params.v_reset = f32s(rng, -0.5, 0.3),
            Param::VInit => params.v_init = if rng.chance(40) { PerNeuron::Scalar(0.0) } else { f32s(rng, -1.0, 1.0) },
            Param::Reset => params.reset = [Reset::VReset, Reset::Subtract, Reset::Zero][rng.below(3) as usize],
            Param::AlphaAdapt => params.alpha_adapt = f32s(rng, 0.5, 1.0),
            Param::AdaptIncrement => params.adapt_increment = f32s(rng, -0.1, 1.5),
            // Izhikevich's published regimes (regular, bursting, fast spiking, ...) lie within.
            Param::A => params.a = f32s(rng, 0.01, 0.1),
            Param::B => params.b = f32s(rng, 0.1, 0.3),
            Param::C => params.c = f32s(rng, -70.0, -45.0),
            Param::D => params.d = f32s(rng, 0.0, 8.0),
            Param::FiringProb => {
                params.firing_prob = if rng.chance(20) { PerNeuron::Scalar(1.0) } else { f32s(rng, 0.0, 1.0) }
            }
            Param::Seed => params.seed = rng.next(),
            // Reversal potentials about and below a threshold of about 1, as PyNN's cells have
            // them; conductances of a few hundredths a unit, so that a busy step nears 1.
            Param::EExc => params.e_exc = f32s(rng, 1.0, 6.0),
            Param::EInh => params.e_inh = f32s(rng, -2.0, 0.0),
            Param::GUnitExc => params.g_unit_exc = f32s(rng, 0.0, 0.03),
            Param::GUnitInh => params.g_unit_inh = f32s(rng, 0.0, 0.03),
            // PyNN's alpha cells have a rise of about half their current's weight.
            Param::RiseExc => params.rise_exc = f32s(rng, 0.0, 1.5),
            Param::RiseInh => params.rise_inh = f32s(rng, 0.0, 1.5),
        }
    }
    if model == Model::Izhikevich {
        // Its membrane lives in millivolts, with its input current in the bias.
        params.v_init = f32s(rng, -75.0, -50.0);
        params.bias = if rng.chance(30) { PerNeuron::Scalar(0.0) } else { f32s(rng, 0.0, 12.0) };
    }
    if model == Model::QuboNeuron {
        // Its threshold is its noise's spread: past about 1 the cubic term's pull is lost.
        params.theta = f32s(rng, 0.05, 0.6);
    }
    params
}

/// A random stimulus for the spike sources of `network`, as a pure function of `seed`.
pub fn random_stimulus(seed: u64, network: &Network, steps: u32) -> Vec<SourceStimulus> {
    stimulus_with(&mut Rng(seed), network, steps)
}

/// Random valid live inputs for a run of `steps`: (arrival step, input), in arrival order. Each
/// arrives at or a few steps before the step it is for; generator updates bring generators that
/// start at or after their step.
pub fn random_live_inputs(seed: u64, network: &Network, steps: u32) -> Vec<(u32, Applied)> {
    let rng = &mut Rng(seed ^ 0x11fe);
    let sources: Vec<&Population> = network.populations.iter().filter(|p| p.model == Model::SpikeSource).collect();
    if sources.is_empty() || steps == 0 {
        return Vec::new();
    }
    let mut inputs: Vec<(u32, Applied)> = (0..rng.below(6))
        .map(|_| {
            let step = rng.below(steps as u64) as u32;
            let arrival = step.saturating_sub(rng.below(4) as u32);
            let pop = sources[rng.below(sources.len() as u64) as usize];
            let input = if rng.chance(50) {
                let neurons = (0..=rng.below(4)).map(|_| rng.below(pop.size as u64) as u32).collect();
                EngineInput::Inject(Inject { population: pop.name.clone(), neurons })
            } else {
                let stimulus = stimulus_with(rng, network, steps);
                let generators = stimulus
                    .into_iter()
                    .filter(|s| s.population == pop.name)
                    .flat_map(|s| s.generators)
                    .map(|g| delayed(g, step))
                    .collect();
                EngineInput::SetGenerators(SetGenerators { population: pop.name.clone(), generators })
            };
            (arrival, Applied { step, input })
        })
        .collect();
    inputs.sort_by_key(|(arrival, _)| *arrival);
    inputs
}

/// `generator` moved `by` steps later.
fn delayed(generator: Generator, by: u32) -> Generator {
    match generator {
        Generator::Times(list) => Generator::Times(
            list.into_iter()
                .map(|nt| NeuronTimes { neuron: nt.neuron, steps: nt.steps.into_iter().map(|s| s + by).collect() })
                .collect(),
        ),
        Generator::Periodic(p) => {
            Generator::Periodic(Periodic { start: p.start + by, stop: p.stop.map(|s| s + by), ..p })
        }
        Generator::Schedule(segments) => Generator::Schedule(
            segments.into_iter().map(|s| Segment { from: s.from + by, to: s.to + by, ..s }).collect(),
        ),
        Generator::Poisson(p) => Generator::Poisson(Poisson { start: p.start + by, stop: p.stop.map(|s| s + by), ..p }),
        Generator::PoissonRefractory(r) => {
            Generator::PoissonRefractory(PoissonRefractory { start: r.start + by, stop: r.stop.map(|s| s + by), ..r })
        }
    }
}

fn random_poisson(rng: &mut Rng, size: u32, steps: u32) -> Poisson {
    Poisson {
        p: if rng.chance(50) {
            PerNeuron::Scalar(rng.float(0.0, 0.5) as f64)
        } else {
            PerNeuron::Each((0..size).map(|_| rng.float(0.0, 0.5) as f64).collect())
        },
        seed: rng.next(),
        start: rng.below(5) as u32,
        stop: rng.chance(50).then(|| 5 + rng.below(steps as u64) as u32),
    }
}

fn stimulus_with(rng: &mut Rng, network: &Network, steps: u32) -> Vec<SourceStimulus> {
    let mut stimulus = Vec::new();
    for pop in network.populations.iter().filter(|p| p.model == Model::SpikeSource) {
        let size = pop.size;
        let generators = (0..=rng.below(3))
            .map(|_| match rng.below(5) {
                0 => Generator::Times(
                    (0..rng.below(size as u64 + 2))
                        .map(|_| NeuronTimes {
                            neuron: rng.below(size as u64) as u32,
                            steps: (0..rng.below(5)).map(|_| rng.below(steps as u64 + 3) as u32).collect(),
                        })
                        .collect(),
                ),
                1 => {
                    let start = rng.below(steps as u64 / 2 + 1) as u32;
                    Generator::Periodic(Periodic {
                        isi: rng.per_neuron_u32(size, 12),
                        phase: rng.per_neuron_u32(size, 6),
                        start,
                        stop: rng.chance(50).then(|| start + 1 + rng.below(steps as u64) as u32),
                    })
                }
                2 => {
                    let mut from = rng.below(5) as u32;
                    Generator::Schedule(
                        (0..=rng.below(3))
                            .map(|_| {
                                let to = from + 1 + rng.below(steps as u64 / 2 + 2) as u32;
                                let segment = Segment {
                                    from,
                                    to,
                                    isi: rng.per_neuron_u32(size, 9),
                                    phase: rng.per_neuron_u32(size, 4),
                                };
                                from = to + rng.below(3) as u32;
                                segment
                            })
                            .collect(),
                    )
                }
                3 => Generator::Poisson(random_poisson(rng, size, steps)),
                _ => {
                    let Poisson { p, seed, start, stop } = random_poisson(rng, size, steps);
                    let refractory = rng.per_neuron_u32(size, 6);
                    Generator::PoissonRefractory(PoissonRefractory { p, seed, refractory, start, stop })
                }
            })
            .collect();
        stimulus.push(SourceStimulus { population: pop.name.clone(), generators });
    }
    stimulus
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generated_jobs_are_valid_and_have_every_model_and_reset() {
        let (mut models, mut resets) = (std::collections::HashSet::new(), std::collections::HashSet::new());
        for seed in 0..2000 {
            let job = random_job(seed, Shape::default());
            if let Err(e) = validate(&job, &Limits::default()) {
                panic!("seed {seed}: {e}");
            }
            for pop in &job.network.populations {
                models.insert(pop.model);
                resets.insert(pop.params.reset);
            }
        }
        assert_eq!(models.len(), Model::ALL.len(), "{models:?}");
        assert_eq!(resets.len(), 3, "{resets:?}");
        let kinds: std::collections::HashSet<_> = (0..200)
            .flat_map(|seed| random_job(seed, Shape::default()).currents)
            .map(|c| std::mem::discriminant(&c.source))
            .collect();
        assert_eq!(kinds.len(), 3, "every kind of current source");
    }
}
