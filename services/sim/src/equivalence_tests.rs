//! The engine laws, as properties over random jobs: fast == reference, batch == single runs,
//! spike for spike and voltage bit pattern for bit pattern.

use crate::testgen::{jobs, random_stimulus, Shape};
use crate::{run, BatchEngine, FastEngine, ReferenceEngine};
use proptest::prelude::*;
use s2_proto::{Job, Limits, RunResult};

/// Everything but the timings, with voltages as bit patterns.
fn observable(result: &RunResult) -> impl PartialEq + std::fmt::Debug {
    let voltages: Vec<_> = result.voltages.iter().map(|t| (t.population.clone(), t.neuron, t.bits())).collect();
    let counts = result.summary.spike_counts.clone();
    (result.batches.clone(), voltages, counts, result.summary.steps)
}

fn run_fast(job: &Job) -> RunResult {
    run(&mut FastEngine::new(job, &Limits::default()).unwrap(), job)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn fast_engine_equals_reference(job in jobs(Shape::default())) {
        let reference = run(&mut ReferenceEngine::new(&job, &Limits::default()).unwrap(), &job);
        let fast = run_fast(&job);
        prop_assert_eq!(observable(&fast), observable(&reference));
        let mut portable = FastEngine::new(&job, &Limits::default()).unwrap();
        portable.use_baseline_simd();
        prop_assert_eq!(observable(&run(&mut portable, &job)), observable(&reference));
    }

    /// Populations of hundreds of neurons: blocks at rest, partial blocks and padding.
    #[test]
    fn fast_engine_equals_reference_on_large_populations(
        job in jobs(Shape { max_populations: 3, max_size: 300, max_projections: 4, max_steps: 250 })
    ) {
        let reference = run(&mut ReferenceEngine::new(&job, &Limits::default()).unwrap(), &job);
        prop_assert_eq!(observable(&run_fast(&job)), observable(&reference));
    }

    #[test]
    fn batch_equals_single_runs(job in jobs(Shape::default()), seeds in proptest::collection::vec(any::<u64>(), 1..6)) {
        let stimuli: Vec<_> = seeds.iter().map(|&s| random_stimulus(s, &job.network, job.run.steps)).collect();
        let batch = BatchEngine::new(&job.network, &stimuli, &job.run, &Limits::default()).unwrap();
        let results = batch.run(2);
        prop_assert_eq!(results.len(), stimuli.len());
        for (stimulus, batched) in stimuli.iter().zip(&results) {
            let single = Job { stimulus: stimulus.clone(), ..job.clone() };
            prop_assert_eq!(observable(batched), observable(&run_fast(&single)));
        }
    }
}

/// The sequence generator wakes resting blocks of its rotation and readout populations as the
/// activity travels: the case the fast engine's resting-block shortcut must get exactly right.
#[test]
fn fast_engine_equals_reference_on_the_sequence_generator() {
    use crate::seqgen::{design, SeqGenParams};
    for nodes in [130, 300] {
        let mut job = design(&SeqGenParams { nodes, steps: 1500, ..SeqGenParams::default() }).unwrap().job;
        for pop in &mut job.network.populations[..4] {
            pop.record.voltages = s2_proto::VoltageRecord::All;
        }
        let reference = run(&mut ReferenceEngine::new(&job, &Limits::default()).unwrap(), &job);
        assert_eq!(observable(&run_fast(&job)), observable(&reference), "N={nodes}");
    }
}
