//! The reference engine: the plainest possible reading of `proto/MODEL.md`.
//!
//! Connectors are expanded into one synapse each, every neuron is visited every step, and every
//! generator rule is evaluated literally. It is the oracle the other engines are tested against,
//! so clarity beats speed everywhere here.

use crate::{Engine, Layout};
use s2_proto::model::{self, Adaptation, AlphaShape, Conductance, Izhikevich, Membrane, DELAY_SLOTS};
use s2_proto::{CurrentSource, Generator, Model, Receptor, SourceStimulus, ValidJob};

struct Neuron {
    model: Model,
    membrane: Membrane,
    /// Whether a spike subtracts the threshold (`reset: subtract`).
    subtract: bool,
    adaptation: Adaptation,
    izhikevich: Izhikevich,
    conductance: Conductance,
    alpha_shape: AlphaShape,
    /// `lif_alpha`: the excitatory and inhibitory rises.
    rise: [f32; 2],
    /// `lif_prob`, `qubo_neuron`: its population's seed, its index there and (`lif_prob`) its
    /// draw's threshold.
    chance: (u64, u32, u64),
    alpha: [f32; 3],
    v: f32,
    /// The model's second variable: `alif`'s threshold adaptation, `izhikevich`'s recovery.
    second: f32,
    traces: [f32; 3],
    refractory_left: u32,
    /// Pending integer input per channel and delay slot.
    ring: [[i64; DELAY_SLOTS]; 3],
    /// In a population with injected currents, the job's injections that reach this neuron.
    currents: Option<Vec<usize>>,
}

struct Synapse {
    post: usize,
    channel: usize,
    weight: i64,
    delay: u32,
}

/// The reference engine: every synapse expanded and every neuron visited each step;
/// the oracle the other engines are tested against.
pub struct ReferenceEngine {
    layout: Layout,
    neurons: Vec<Neuron>,
    /// Outgoing synapses of each neuron, by global id.
    outgoing: Vec<Vec<Synapse>>,
    /// Stimulus of each population (empty for non-sources), each generator with the step from
    /// which each neuron may fire again (`poisson_refractory`'s dead time; 0 for the others).
    stimulus: Vec<Vec<(Generator, Vec<u32>)>>,
    /// The job's injected currents.
    currents: Vec<CurrentSource>,
    step: u32,
    fired: Vec<u32>,
}

impl ReferenceEngine {
    /// A fresh simulation of `job`.
    pub fn new(job: &ValidJob) -> Self {
        let network = &job.network;
        let layout = Layout::of(network);
        let mut neurons = Vec::new();
        for pop in &network.populations {
            let p = &pop.params;
            for i in 0..pop.size as usize {
                neurons.push(Neuron {
                    model: pop.model,
                    membrane: Membrane::of(p, i),
                    subtract: model::subtracts(p),
                    adaptation: Adaptation::of(p, i),
                    izhikevich: Izhikevich::of(p, i),
                    conductance: Conductance::of(p, i),
                    alpha_shape: AlphaShape::of(p, i),
                    rise: [0.0; 2],
                    chance: (p.seed, i as u32, model::firing_threshold(p.firing_prob.get(i))),
                    alpha: Receptor::ALL.map(|r| p.alpha(r).get(i)),
                    v: p.v_init.get(i),
                    second: match pop.model {
                        Model::Izhikevich => Izhikevich::initial_recovery(p.b.get(i), p.v_init.get(i)),
                        _ => 0.0,
                    },
                    traces: [0.0; 3],
                    refractory_left: 0,
                    ring: [[0; DELAY_SLOTS]; 3],
                    currents: None,
                });
            }
        }
        for (k, injection) in job.currents.iter().enumerate() {
            let p = job.population_index(&injection.population).unwrap();
            let (base, size) = (layout.offsets[p] as usize, layout.size(p));
            for i in 0..size {
                neurons[base + i as usize].currents.get_or_insert_with(Vec::new);
            }
            for i in injection.reached(size) {
                neurons[base + i as usize].currents.as_mut().unwrap().push(k);
            }
        }
        let currents = job.currents.iter().map(|c| c.source.clone()).collect();
        let mut outgoing: Vec<Vec<Synapse>> = (0..neurons.len()).map(|_| Vec::new()).collect();
        for proj in &network.projections {
            let pre = job.population_index(&proj.pre).unwrap();
            let post = job.population_index(&proj.post).unwrap();
            let (pre_base, post_base) = (layout.offsets[pre] as usize, layout.offsets[post] as usize);
            let channel = proj.receptor.index();
            proj.connector.for_each_synapse(layout.size(pre), layout.size(post), |i, j, weight, delay| {
                outgoing[pre_base + i as usize].push(Synapse { post: post_base + j as usize, channel, weight, delay });
            });
        }
        let mut stimulus: Vec<Vec<(Generator, Vec<u32>)>> = vec![Vec::new(); network.populations.len()];
        for SourceStimulus { population, generators } in &job.stimulus {
            let p = job.population_index(population).unwrap();
            let ready = vec![0; layout.size(p) as usize];
            stimulus[p].extend(generators.iter().map(|g| (g.clone(), ready.clone())));
        }
        ReferenceEngine { layout, neurons, outgoing, stimulus, currents, step: 0, fired: Vec::new() }
    }
}

/// Whether source neuron `i` fires at `step` under `generator`, by the rules of MODEL.md
/// (`ready`: the step from which a dead time lets it fire).
fn generator_fires(generator: &Generator, i: usize, step: u32, ready: &mut u32) -> bool {
    match generator {
        Generator::Times(list) => list.iter().any(|nt| nt.neuron as usize == i && nt.steps.contains(&step)),
        Generator::Periodic(p) => {
            model::periodic_fires(step, p.start, p.stop.unwrap_or(u32::MAX), p.isi.get(i), p.phase.get(i))
        }
        Generator::Schedule(segments) => {
            segments.iter().any(|s| model::periodic_fires(step, s.from, s.to, s.isi.get(i), s.phase.get(i)))
        }
        Generator::Poisson(p) => {
            step >= p.start
                && step < p.stop.unwrap_or(u32::MAX)
                && model::poisson_fires(p.seed, i as u32, step, model::poisson_threshold(p.p.get(i)))
        }
        Generator::PoissonRefractory(r) => {
            let threshold = model::poisson_threshold(r.p.get(i));
            step >= r.start
                && step < r.stop.unwrap_or(u32::MAX)
                && model::poisson_fires_after(r.seed, i as u32, step, threshold, r.refractory.get(i), ready)
        }
    }
}

impl Engine for ReferenceEngine {
    fn name(&self) -> &'static str {
        "reference"
    }

    fn step(&mut self) {
        let step = self.step;
        let slot = model::current_slot(step);
        self.fired.clear();
        for pop in 0..self.layout.names.len() {
            let base = self.layout.offsets[pop] as usize;
            for i in 0..self.layout.size(pop) as usize {
                let neuron = &mut self.neurons[base + i];
                let spiked = if neuron.model == Model::SpikeSource {
                    // Every generator is asked (not `any`): a dead time follows its own spikes.
                    self.stimulus[pop]
                        .iter_mut()
                        .fold(false, |fired, (g, ready)| generator_fires(g, i, step, &mut ready[i]) | fired)
                } else {
                    for channel in 0..3 {
                        let input = std::mem::take(&mut neuron.ring[channel][slot]) as i32;
                        let (alpha, trace) = (neuron.alpha[channel], &mut neuron.traces[channel]);
                        match neuron.rise.get_mut(channel) {
                            Some(rise) if neuron.model == Model::LifAlpha => {
                                model::alpha_channel(alpha, trace, rise, input);
                            }
                            _ => *trace = model::decay_and_add(alpha, *trace, input),
                        }
                    }
                    let [exc, inh, gain] = neuron.traces;
                    let drive = model::combine(neuron.model, exc, inh, gain);
                    // MODEL.md §6b: the bias in force is the bias plus the step's currents.
                    let (mut membrane, mut izhikevich) = (neuron.membrane, neuron.izhikevich);
                    if let Some(reaching) = &neuron.currents {
                        let injected = reaching.iter().fold(0.0, |sum, &k| {
                            model::add_current(sum, model::current_value(&self.currents[k], i as u32, step))
                        });
                        membrane.bias = model::biased(membrane.bias, injected);
                        izhikevich.bias = model::biased(izhikevich.bias, injected);
                    }
                    let (m, v, left) = (&membrane, &mut neuron.v, &mut neuron.refractory_left);
                    let (k, subtract, second) = (&neuron.adaptation, neuron.subtract, &mut neuron.second);
                    match neuron.model {
                        Model::Alif => model::adaptive_step(m, k, subtract, v, second, left, drive),
                        Model::Izhikevich => model::izhikevich_step(&izhikevich, v, second, drive),
                        Model::LifProb => {
                            let (seed, index, threshold) = neuron.chance;
                            let fires = |_| model::poisson_fires(seed, index, step, threshold);
                            model::probabilistic_step(m, subtract, v, left, drive, fires)
                        }
                        Model::QuboNeuron => {
                            let (seed, index, _) = neuron.chance;
                            model::qubo_step(m, subtract, v, drive, model::normal_draw(seed, index, step))
                        }
                        Model::LifCond => {
                            let drive = model::conductance_drive(&neuron.conductance, *v, exc, inh);
                            model::membrane_step(m, subtract, v, left, drive)
                        }
                        Model::LifAlpha => {
                            let drive = model::alpha_drive(&neuron.alpha_shape, [exc, inh], neuron.rise);
                            model::membrane_step(m, subtract, v, left, drive)
                        }
                        Model::Lif | Model::LifGain | Model::LifGated => {
                            model::membrane_step(m, subtract, v, left, drive)
                        }
                        Model::SpikeSource => unreachable!("sources have no membrane"),
                    }
                };
                if spiked {
                    self.fired.push((base + i) as u32);
                }
            }
        }
        for &pre in &self.fired {
            for s in &self.outgoing[pre as usize] {
                self.neurons[s.post].ring[s.channel][model::arrival_slot(step, s.delay)] += s.weight;
            }
        }
        self.step += 1;
    }

    fn fired(&self) -> &[u32] {
        &self.fired
    }

    fn voltage(&self, population: usize, neuron: u32) -> f32 {
        self.neurons[(self.layout.offsets[population] + neuron) as usize].v
    }
}
