//! Injected currents in the fast engine (MODEL.md §6b): a population with currents keeps its
//! own copy of its parameters, whose biases are those in force at the step, computed before its
//! neurons' update. Such a population is compiled as one whose neurons all differ and never
//! rest, so no block skips the bias.

use super::*;
use s2_proto::{CurrentInjection, CurrentSource};

/// The currents of one population, as compiled: each source with the neurons it reaches.
pub(super) type PopulationCurrents = Vec<(CurrentSource, Vec<u32>)>;

/// Each population's currents (empty for those without), in job order.
pub(super) fn by_population(layout: &Layout, currents: &[CurrentInjection]) -> Vec<PopulationCurrents> {
    let mut out: Vec<PopulationCurrents> = layout.names.iter().map(|_| Vec::new()).collect();
    for injection in currents {
        let p = layout.names.iter().position(|n| *n == injection.population).expect("validated population");
        out[p].push((injection.source.clone(), injection.reached(layout.size(p))));
    }
    out
}

/// A population's parameters with the biases of the current step, and what computes them.
pub(super) struct Driven {
    pub(super) params: NeuronParams,
    /// The population's own bias, per lane (padding lanes 0).
    base: Vec<f32>,
    /// This step's sum of currents, per lane.
    sums: Vec<f32>,
}

impl Driven {
    /// The copy of `params` (a population compiled as driven: one entry per block).
    pub(super) fn new(params: &NeuronParams) -> Driven {
        let base: Vec<f32> = params.membrane.iter().flat_map(|m| m.bias.0).collect();
        Driven { params: params.clone(), sums: vec![0.0; base.len()], base }
    }

    /// Set the biases in force at `step` from the population's `currents`.
    pub(super) fn at(&mut self, step: u32, currents: &PopulationCurrents) {
        let sums = &mut self.sums;
        sums.fill(0.0);
        for (source, reached) in currents {
            let add = |sums: &mut [f32], i: u32, value: f32| {
                sums[i as usize] = model::add_current(sums[i as usize], value);
            };
            match source {
                CurrentSource::Noise(_) => {
                    reached.iter().for_each(|&i| add(sums, i, model::current_value(source, i, step)));
                }
                // The same value for every neuron reached: found once.
                CurrentSource::Steps(_) | CurrentSource::Sine(_) => {
                    let value = model::current_value(source, 0, step);
                    reached.iter().for_each(|&i| add(sums, i, value));
                }
            }
        }
        let izhikevich = self.params.model == Model::Izhikevich;
        for (b, membrane) in self.params.membrane.iter_mut().enumerate() {
            let bias = F8(std::array::from_fn(|lane| {
                let i = b * WIDTH + lane;
                model::biased(self.base[i], self.sums[i])
            }));
            membrane.bias = bias;
            if izhikevich {
                self.params.izhikevich[b].bias = bias;
            }
        }
    }
}
