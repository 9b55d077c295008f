//! The checks of a job's network, stimulus and run settings, each problem recorded with its
//! path.

use super::*;

/// Largest worst-case |sum| of the inputs of one channel in one step that stays exact in the i32
/// delay ring.
pub(super) const MAX_INPUT_MAGNITUDE: u64 = i32::MAX as u64;

pub(super) struct Checker<'a> {
    pub(super) network: &'a Network,
    pub(super) stimulus: &'a [SourceStimulus],
    pub(super) run: &'a RunSettings,
    pub(super) limits: &'a Limits,
    pub(super) errors: SpecErrors,
    pub(super) by_name: HashMap<&'a str, usize>,
}

impl<'a> Checker<'a> {
    pub(super) fn fail(&mut self, path: impl Into<String>, problem: Problem) {
        self.errors.push(SpecError { path: path.into(), problem });
    }

    pub(super) fn limit(&mut self, path: &str, what: &'static str, value: u64, limit: u64) {
        if value > limit {
            self.fail(path, Problem::LimitExceeded { what, value, limit });
        }
    }

    pub(super) fn population(&mut self, path: String, name: &str) -> Option<&'a Population> {
        if let Some(&i) = self.by_name.get(name) {
            Some(&self.network.populations[i])
        } else {
            // A refusal stays small, whatever was sent.
            let mut end = name.len().min(MAX_NAME_BYTES);
            while !name.is_char_boundary(end) {
                end -= 1;
            }
            let shown = if end < name.len() { format!("{}…", &name[..end]) } else { name.to_string() };
            self.fail(path, Problem::UnknownPopulation { name: shown });
            None
        }
    }

    pub(super) fn array_len<T: Copy>(&mut self, path: &str, value: &PerNeuron<T>, size: u32) -> bool {
        match value.array_len() {
            Some(len) if len != size as usize => {
                self.fail(path, Problem::LengthMismatch { expected: size, got: len });
                false
            }
            _ => true,
        }
    }

    /// Check each value of a per-neuron parameter; `path` names the parameter.
    pub(super) fn each_f32(
        &mut self,
        path: &str,
        value: &PerNeuron<f32>,
        size: u32,
        check: impl Fn(f32) -> Option<Problem>,
    ) {
        if !self.array_len(path, value, size) {
            return;
        }
        let scalar = value.array_len().is_none();
        for (i, v) in value.values().enumerate() {
            let problem = if v.is_finite() { check(v) } else { Some(Problem::NotFinite { value: v as f64 }) };
            if let Some(problem) = problem {
                let at = if scalar { path.to_string() } else { format!("{path}[{i}]") };
                self.fail(at, problem);
            }
        }
    }

    pub(super) fn weight(&mut self, path: String, weight: i64, format: WeightFormat) {
        if !format.holds(weight) {
            let m = format.magnitude() as i64;
            self.fail(path, Problem::WeightOutOfFormat { value: weight, format: format.name(), min: -m, max: m - 1 });
        }
    }

    pub(super) fn delay(&mut self, path: String, delay: u32) {
        if delay > MAX_DELAY {
            self.fail(path, Problem::DelayTooLarge { value: delay, max: MAX_DELAY });
        }
    }

    pub(super) fn index(&mut self, path: String, index: u32, population: &Population) -> bool {
        if index >= population.size {
            self.fail(
                path,
                Problem::IndexOutOfRange {
                    index: index as u64,
                    population: population.name.clone(),
                    size: population.size,
                },
            );
            return false;
        }
        true
    }

    pub(super) fn check(mut self) -> Result<(), SpecErrors> {
        let run = self.run;
        self.limit("run.steps", "steps", run.steps as u64, self.limits.max_steps as u64);
        if run.batch_steps == 0 {
            self.fail("run.batch_steps", Problem::Zero);
        }
        self.populations();
        self.projections();
        self.stimulus();
        if self.errors.is_empty() {
            Ok(())
        } else {
            Err(self.errors)
        }
    }

    pub(super) fn populations(&mut self) {
        let network = self.network;
        let mut neurons = 0u64;
        for (i, pop) in network.populations.iter().enumerate() {
            let path = format!("network.populations[{i}]");
            if pop.name.is_empty() {
                self.fail(format!("{path}.name"), Problem::EmptyName);
            } else if pop.name.len() > MAX_NAME_BYTES {
                self.fail(format!("{path}.name"), Problem::NameTooLong { bytes: pop.name.len() });
            } else if self.by_name.contains_key(pop.name.as_str()) {
                // Reported once: references keep resolving to the first of that name, as the
                // engines resolve them, so they add no errors of their own.
                self.fail(format!("{path}.name"), Problem::DuplicatePopulation { name: pop.name.clone() });
            } else {
                self.by_name.insert(&pop.name, i);
            }
            if pop.size == 0 {
                self.fail(format!("{path}.size"), Problem::EmptyPopulation);
            }
            neurons += pop.size as u64;
            self.params(&path, pop);
            if let VoltageRecord::Neurons(list) = &pop.record.voltages {
                for (k, &n) in list.iter().enumerate() {
                    self.index(format!("{path}.record.voltages.neurons[{k}]"), n, pop);
                }
            }
            if pop.record.voltages != VoltageRecord::None && pop.model == Model::SpikeSource {
                self.fail(format!("{path}.record.voltages"), Problem::VoltageOfSource);
            }
        }
        self.limit("network.populations", "total neurons", neurons, self.limits.max_neurons);
        self.limit(
            "network.populations",
            "recorded voltage samples (neurons × steps)",
            network.voltage_samples(self.run.steps),
            self.limits.max_voltage_samples,
        );
    }

    /// A step range `[start, stop)` of the field at `path` (its `stop` at `{path}.stop`), empty
    /// or running forward.
    pub(super) fn step_range(&mut self, path: &str, start: u32, stop: Option<u32>) {
        if let Some(stop) = stop.filter(|&stop| stop < start) {
            self.fail(format!("{path}.stop"), Problem::BadRange { from: start, to: stop });
        }
    }

    /// A Poisson generator's probabilities and range, `path` naming it.
    pub(super) fn poisson(&mut self, path: &str, p: &Poisson, size: u32) {
        let ppath = format!("{path}.p");
        if self.array_len(&ppath, &p.p, size) {
            let scalar = p.p.array_len().is_none();
            for (k, v) in p.p.values().enumerate() {
                if !(0.0..=1.0).contains(&v) {
                    let at = if scalar { ppath.clone() } else { format!("{ppath}[{k}]") };
                    self.fail(at, Problem::ProbabilityOutOfRange { value: v });
                }
            }
        }
        self.step_range(path, p.start, p.stop);
    }

    pub(super) fn params(&mut self, path: &str, pop: &Population) {
        let (p, size, definition) = (&pop.params, pop.size, pop.model.definition());
        let decay = |v: f32| (!(0.0..=1.0).contains(&v)).then_some(Problem::DecayOutOfRange { value: v });
        let any = |_: f32| None;
        for param in Param::ALL {
            let at = format!("{path}.params.{}", param.name());
            if !definition.params.contains(&param) {
                // A channel's decay is never read where the model lacks the channel (no
                // projection may target it), so jobs may keep one there.
                if param.channel().is_none() && !param.is_default(p) {
                    self.fail(at, Problem::ParamNotOnModel { param: param.name(), model: definition.name });
                }
                continue;
            }
            match param {
                Param::Theta => {
                    self.each_f32(&at, &p.theta, size, |v| {
                        (v <= 0.0).then_some(Problem::ThetaNotPositive { value: v })
                    });
                }
                Param::Beta => self.each_f32(&at, &p.beta, size, decay),
                Param::AlphaExc => self.each_f32(&at, &p.alpha_exc, size, decay),
                Param::AlphaInh => self.each_f32(&at, &p.alpha_inh, size, decay),
                Param::AlphaGain => self.each_f32(&at, &p.alpha_gain, size, decay),
                Param::AlphaAdapt => self.each_f32(&at, &p.alpha_adapt, size, decay),
                Param::Bias => self.each_f32(&at, &p.bias, size, any),
                Param::VReset => self.each_f32(&at, &p.v_reset, size, any),
                Param::VInit => self.each_f32(&at, &p.v_init, size, any),
                Param::AdaptIncrement => self.each_f32(&at, &p.adapt_increment, size, any),
                Param::A => self.each_f32(&at, &p.a, size, any),
                Param::B => self.each_f32(&at, &p.b, size, any),
                Param::C => self.each_f32(&at, &p.c, size, any),
                Param::D => self.each_f32(&at, &p.d, size, any),
                Param::EExc => self.each_f32(&at, &p.e_exc, size, any),
                Param::EInh => self.each_f32(&at, &p.e_inh, size, any),
                Param::GUnitExc => self.each_f32(&at, &p.g_unit_exc, size, any),
                Param::GUnitInh => self.each_f32(&at, &p.g_unit_inh, size, any),
                Param::RiseExc => self.each_f32(&at, &p.rise_exc, size, any),
                Param::RiseInh => self.each_f32(&at, &p.rise_inh, size, any),
                Param::FiringProb => self.each_f32(&at, &p.firing_prob, size, |v| {
                    (!(0.0..=1.0).contains(&v)).then_some(Problem::ProbabilityOutOfRange { value: v as f64 })
                }),
                Param::Refractory => {
                    self.array_len(&at, &p.refractory, size);
                }
                Param::Seed | Param::Reset => {}
            }
        }
    }

    pub(super) fn projections(&mut self) {
        let network = self.network;
        let mut stored_synapses = 0u64;
        // Worst-case |sum| of the inputs per (post population, channel) per step, for the
        // exact-sum bound.
        let mut fan_in: HashMap<(usize, Receptor), u64> = HashMap::new();
        for (i, proj) in network.projections.iter().enumerate() {
            let path = format!("network.projections[{i}]");
            let pre = self.population(format!("{path}.pre"), &proj.pre);
            let post = self.population(format!("{path}.post"), &proj.post);
            if let Some(post) = post {
                if post.model == Model::SpikeSource {
                    self.fail(format!("{path}.post"), Problem::ProjectionOntoSource);
                } else if !post.model.receptors().contains(&proj.receptor) {
                    let available = post.model.receptors().iter().map(|r| r.name()).collect::<Vec<_>>().join(", ");
                    self.fail(
                        format!("{path}.receptor"),
                        Problem::ReceptorNotOnModel {
                            receptor: proj.receptor.name(),
                            model: post.model.name(),
                            available,
                        },
                    );
                }
            }
            let cpath = format!("{path}.connector");
            let (Some(pre), Some(post)) = (pre, post) else {
                continue;
            };
            let same_size = |checker: &mut Self, connector: &'static str| {
                if pre.size != post.size {
                    checker.fail(cpath.clone(), Problem::SizeMismatch { connector, pre: pre.size, post: post.size });
                }
            };
            let inputs = match &proj.connector {
                Connector::OneToOne(w) => {
                    same_size(self, "one_to_one");
                    self.weight(format!("{cpath}.one_to_one.weight"), w.weight, proj.weights);
                    self.delay(format!("{cpath}.one_to_one.delay"), w.delay);
                    stored_synapses += pre.size as u64;
                    1
                }
                Connector::RingShift(r) => {
                    same_size(self, "ring_shift");
                    self.weight(format!("{cpath}.ring_shift.weight"), r.weight, proj.weights);
                    self.delay(format!("{cpath}.ring_shift.delay"), r.delay);
                    stored_synapses += pre.size as u64;
                    1
                }
                Connector::AllToAll(a) => {
                    self.weight(format!("{cpath}.all_to_all.weight"), a.weight, proj.weights);
                    self.delay(format!("{cpath}.all_to_all.delay"), a.delay);
                    pre.size as u64
                }
                Connector::List(list) => {
                    let mut per_post: HashMap<u32, u64> = HashMap::new();
                    for (k, s) in list.iter().enumerate() {
                        let spath = format!("{cpath}.list[{k}]");
                        self.index(format!("{spath}.pre"), s.pre, pre);
                        self.index(format!("{spath}.post"), s.post, post);
                        self.weight(format!("{spath}.weight"), s.weight, proj.weights);
                        self.delay(format!("{spath}.delay"), s.delay);
                        *per_post.entry(s.post).or_default() += 1;
                    }
                    stored_synapses += list.len() as u64;
                    per_post.values().copied().max().unwrap_or(0)
                }
            };
            if let Some(&post_index) = self.by_name.get(proj.post.as_str()) {
                let total = fan_in.entry((post_index, proj.receptor)).or_default();
                *total = total.saturating_add(inputs.saturating_mul(proj.weights.magnitude()));
                if *total > MAX_INPUT_MAGNITUDE {
                    let value = *total;
                    self.fail(path, Problem::FanInTooLarge { value, limit: MAX_INPUT_MAGNITUDE });
                }
            }
        }
        self.limit("network.projections", "stored synapses", stored_synapses, self.limits.max_synapses);
    }

    pub(super) fn stimulus(&mut self) {
        let mut listed_spikes = 0u64;
        for (i, stim) in self.stimulus.iter().enumerate() {
            let path = format!("stimulus[{i}]");
            let Some(pop) = self.population(format!("{path}.population"), &stim.population) else {
                continue;
            };
            if pop.model != Model::SpikeSource {
                self.fail(
                    format!("{path}.population"),
                    Problem::NotASpikeSource { name: pop.name.clone(), model: pop.model.name() },
                );
                continue;
            }
            for (g, generator) in stim.generators.iter().enumerate() {
                let gpath = format!("{path}.generators[{g}]");
                match generator {
                    Generator::Times(list) => {
                        for (k, nt) in list.iter().enumerate() {
                            self.index(format!("{gpath}.times[{k}].neuron"), nt.neuron, pop);
                            listed_spikes += nt.steps.len() as u64;
                        }
                    }
                    Generator::Periodic(p) => {
                        self.array_len(&format!("{gpath}.periodic.isi"), &p.isi, pop.size);
                        self.array_len(&format!("{gpath}.periodic.phase"), &p.phase, pop.size);
                        self.step_range(&format!("{gpath}.periodic"), p.start, p.stop);
                    }
                    Generator::Schedule(segments) => {
                        let mut previous_end = 0;
                        for (k, s) in segments.iter().enumerate() {
                            let spath = format!("{gpath}.schedule[{k}]");
                            if s.to <= s.from {
                                self.fail(format!("{spath}.to"), Problem::BadRange { from: s.from, to: s.to });
                            }
                            if s.from < previous_end {
                                self.fail(
                                    format!("{spath}.from"),
                                    Problem::OverlappingSegments { from: s.from, previous_end },
                                );
                            }
                            previous_end = previous_end.max(s.to);
                            self.array_len(&format!("{spath}.isi"), &s.isi, pop.size);
                            self.array_len(&format!("{spath}.phase"), &s.phase, pop.size);
                        }
                    }
                    Generator::Poisson(p) => self.poisson(&format!("{gpath}.poisson"), p, pop.size),
                    Generator::PoissonRefractory(r) => {
                        let rpath = format!("{gpath}.poisson_refractory");
                        self.poisson(&rpath, &r.draws(), pop.size);
                        self.array_len(&format!("{rpath}.refractory"), &r.refractory, pop.size);
                    }
                }
            }
        }
        self.limit("stimulus", "listed stimulus spikes", listed_spikes, self.limits.max_stimulus_spikes);
    }

    /// The job's injected currents (MODEL.md §6b); paths start at `currents`. Each names a
    /// population of a model with a bias and its neurons once each; the per-step work (neurons
    /// reached) counts against the stored synapses' limit, the listed changes against the
    /// listed spikes'.
    pub(super) fn currents(&mut self, currents: &[CurrentInjection]) {
        let (mut reached, mut changes) = (0u64, 0u64);
        for (i, injection) in currents.iter().enumerate() {
            let path = format!("currents[{i}]");
            let Some(pop) = self.population(format!("{path}.population"), &injection.population) else {
                continue;
            };
            if !pop.model.definition().params.contains(&Param::Bias) {
                let problem = Problem::NoCurrentInput { name: pop.name.clone(), model: pop.model.name() };
                self.fail(format!("{path}.population"), problem);
            }
            match &injection.neurons {
                Some(neurons) => {
                    let mut seen = std::collections::HashSet::new();
                    for (k, &n) in neurons.iter().enumerate() {
                        let npath = format!("{path}.neurons[{k}]");
                        if self.index(npath.clone(), n, pop) && !seen.insert(n) {
                            self.fail(npath, Problem::DuplicateNeuron { index: n });
                        }
                    }
                    reached += neurons.len() as u64;
                }
                None => reached += pop.size as u64,
            }
            let finite = |checker: &mut Self, field: &str, value: f32| {
                if !value.is_finite() {
                    checker.fail(format!("{path}.source.{field}"), Problem::NotFinite { value: value as f64 });
                }
            };
            match &injection.source {
                CurrentSource::Steps(list) => {
                    for (k, change) in list.iter().enumerate() {
                        finite(self, &format!("steps[{k}].amplitude"), change.amplitude);
                        if k > 0 && change.step <= list[k - 1].step {
                            let problem = Problem::StepsNotIncreasing { step: change.step, previous: list[k - 1].step };
                            self.fail(format!("{path}.source.steps[{k}].step"), problem);
                        }
                    }
                    changes += list.len() as u64;
                }
                CurrentSource::Sine(sine) => {
                    finite(self, "sine.amplitude", sine.amplitude);
                    finite(self, "sine.offset", sine.offset);
                    self.step_range(&format!("{path}.source.sine"), sine.start, sine.stop);
                }
                CurrentSource::Noise(noise) => {
                    finite(self, "noise.mean", noise.mean);
                    finite(self, "noise.stdev", noise.stdev);
                    self.step_range(&format!("{path}.source.noise"), noise.start, noise.stop);
                    if noise.interval == 0 {
                        self.fail(format!("{path}.source.noise.interval"), Problem::Zero);
                    }
                }
            }
        }
        self.limit("currents", "neurons reached by currents", reached, self.limits.max_synapses);
        self.limit("currents", "listed current changes", changes, self.limits.max_stimulus_spikes);
    }
}
