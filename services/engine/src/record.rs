//! The run driver: steps an [`Engine`] and records what the job asks for, the same way for every
//! engine, so results are comparable field by field.

use crate::{Engine, Layout};
use s2_proto::{
    Batcher, Job, PopulationCount, RunResult, RunSummary, SpikeBatch, SpikeEvent, VoltageTrace, FORMAT_VERSION,
};
use std::time::Instant;

/// Receives results while a run is in progress.
pub trait Observer {
    /// Called before each step runs, with the engine (live jobs apply their inputs here).
    fn before_step(&mut self, _step: u32, _engine: &mut dyn Engine) {}
    /// A batch of spikes is complete (it is also kept in the final result, unless
    /// [`Observer::keeps_batches`] says otherwise).
    fn on_batch(&mut self, _batch: &SpikeBatch) {}
    /// Whether the final result keeps the batches; an observer that stores them as they come
    /// says no, so that a run never holds all its spikes in memory.
    fn keeps_batches(&self) -> bool {
        true
    }
    /// Recorded spikes the run may make; asked once, before the first step. A run that makes
    /// more stops at that step (its unfinished batch is dropped) and calls
    /// [`Observer::over_budget`].
    fn spike_budget(&self) -> u64 {
        u64::MAX
    }
    /// The run passed its [`Observer::spike_budget`] and stopped.
    fn over_budget(&mut self) {}
    /// Called after each batch with the number of steps done.
    fn on_progress(&mut self, _steps_done: u32, _steps_total: u32) {}
    /// Asked after each batch; returning false ends the run there (e.g. on cancellation).
    fn keep_going(&mut self) -> bool {
        true
    }
}

impl Observer for () {}

/// Run `job` for its own step count.
pub fn run(engine: &mut dyn Engine, job: &Job) -> RunResult {
    run_with(engine, job, job.run.steps, &mut ())
}

/// Run `job` for `steps` steps, reporting batches and progress to `observer`.
pub fn run_with(engine: &mut dyn Engine, job: &Job, steps: u32, observer: &mut dyn Observer) -> RunResult {
    let layout = Layout::of(&job.network);
    let pops = &job.network.populations;
    let record_spikes: Vec<bool> = pops.iter().map(|p| p.record.spikes).collect();
    let mut targets = Vec::new();
    let mut voltages = Vec::new();
    for (p, pop) in pops.iter().enumerate() {
        for neuron in pop.record.voltages.indices(pop.size) {
            targets.push((p, neuron));
            voltages.push(VoltageTrace {
                population: pop.name.clone(),
                neuron,
                values: Vec::with_capacity(steps as usize),
            });
        }
    }
    let mut counts = vec![0u64; pops.len()];
    let mut batcher = Batcher::new(job.run.batch_steps, steps);
    let mut batches = Vec::new();
    let (keep_batches, budget) = (observer.keeps_batches(), observer.spike_budget());
    let mut recorded = 0u64;

    let started = Instant::now();
    let mut done = 0;
    for step in 0..steps {
        observer.before_step(step, engine);
        engine.step();
        let mut p = 0;
        for &global in engine.fired() {
            while global >= layout.offsets[p + 1] {
                p += 1;
            }
            counts[p] += 1;
            if record_spikes[p] {
                batcher.spikes().push(SpikeEvent { step, population: p as u32, neuron: global - layout.offsets[p] });
                recorded += 1;
            }
        }
        if recorded > budget {
            observer.over_budget();
            done = step + 1;
            break;
        }
        for (trace, &(p, neuron)) in voltages.iter_mut().zip(&targets) {
            trace.values.push(engine.voltage(p, neuron));
        }
        if let Some(finished) = batcher.end_step(step) {
            observer.on_batch(&finished);
            if keep_batches {
                batches.push(finished);
            }
            observer.on_progress(step + 1, steps);
            if !observer.keep_going() {
                done = step + 1;
                break;
            }
        }
        done = step + 1;
    }
    let engine_wall_s = started.elapsed().as_secs_f64();

    let steps = done;
    let total_spikes = counts.iter().sum();
    let per_step = if steps == 0 { 0.0 } else { engine_wall_s / steps as f64 };
    RunResult {
        format: FORMAT_VERSION,
        job_name: job.name.clone(),
        populations: layout.names.clone(),
        sizes: pops.iter().map(|p| p.size).collect(),
        batches,
        voltages,
        summary: RunSummary {
            engine: engine.name().to_string(),
            steps,
            spike_counts: pops
                .iter()
                .zip(&counts)
                .map(|(pop, &spikes)| PopulationCount { population: pop.name.clone(), spikes })
                .collect(),
            total_spikes,
            engine_wall_s,
            us_per_step: per_step * 1e6,
            steps_per_s: if per_step > 0.0 { 1.0 / per_step } else { 0.0 },
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::FastEngine;

    /// Counts what it is given; keeps no batches and allows `budget` spikes.
    struct Budgeted {
        budget: u64,
        delivered: u64,
        over: bool,
    }

    impl Observer for Budgeted {
        fn on_batch(&mut self, batch: &SpikeBatch) {
            self.delivered += batch.spikes.len() as u64;
        }
        fn keeps_batches(&self) -> bool {
            false
        }
        fn spike_budget(&self) -> u64 {
            self.budget
        }
        fn over_budget(&mut self) {
            self.over = true;
        }
    }

    #[test]
    fn a_run_past_its_spike_budget_stops_and_keeps_no_batches_for_an_observer_that_stores_them() {
        let job = s2_proto::codec::job_from_json(include_str!("../../../examples/wta5.json")).unwrap();
        let valid = s2_proto::validate(&job, &s2_proto::Limits::default()).unwrap();
        let full = run(&mut FastEngine::new(&valid), &job);
        let total: u64 = full.spikes().count() as u64;
        assert!(total > 10, "the example fires");

        let mut unlimited = Budgeted { budget: u64::MAX, delivered: 0, over: false };
        let kept = run_with(&mut FastEngine::new(&valid), &job, job.run.steps, &mut unlimited);
        assert!(kept.batches.is_empty() && !unlimited.over);
        assert_eq!((unlimited.delivered, kept.summary.steps), (total, job.run.steps));

        let mut limited = Budgeted { budget: total / 2, delivered: 0, over: false };
        let cut = run_with(&mut FastEngine::new(&valid), &job, job.run.steps, &mut limited);
        assert!(limited.over && limited.delivered <= total / 2, "{} of {}", limited.delivered, total / 2);
        assert!(cut.summary.steps < job.run.steps);
    }
}
