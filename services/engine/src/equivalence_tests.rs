//! The engine laws, as properties over random jobs: fast == reference, batch == single runs,
//! spike for spike and voltage bit pattern for bit pattern.

use crate::testgen::{jobs, random_stimulus, Shape};
use crate::{run, BatchEngine, FastEngine, ReferenceEngine};
use proptest::prelude::*;
use s2_proto::{Job, Limits, RunResult, ValidJob};

/// `job`, which the test made valid.
fn valid(job: &Job) -> ValidJob {
    s2_proto::validate(job, &Limits::default()).unwrap()
}

/// Everything but the timings, with voltages as bit patterns.
fn observable(result: &RunResult) -> impl PartialEq + std::fmt::Debug {
    let voltages: Vec<_> = result.voltages.iter().map(|t| (t.population.clone(), t.neuron, t.bits())).collect();
    let counts = result.summary.spike_counts.clone();
    (result.batches.clone(), voltages, counts, result.summary.steps)
}

fn run_fast(job: &Job) -> RunResult {
    run(&mut FastEngine::new(&valid(job)), job)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn fast_engine_equals_reference(job in jobs(Shape::default())) {
        let reference = run(&mut ReferenceEngine::new(&valid(&job)), &job);
        let fast = run_fast(&job);
        prop_assert_eq!(observable(&fast), observable(&reference));
        let mut portable = FastEngine::new(&valid(&job));
        portable.use_baseline_simd();
        prop_assert_eq!(observable(&run(&mut portable, &job)), observable(&reference));
        let mut tracked = FastEngine::tracking_every_population(&valid(&job));
        prop_assert_eq!(observable(&run(&mut tracked, &job)), observable(&reference));
        let mut by_population = FastEngine::by_population(&valid(&job));
        prop_assert_eq!(observable(&run(&mut by_population, &job)), observable(&reference));
    }

    /// Populations of hundreds of neurons: blocks at rest, partial blocks and padding.
    #[test]
    fn fast_engine_equals_reference_on_large_populations(
        job in jobs(Shape { max_populations: 3, max_size: 300, max_projections: 4, max_steps: 250 })
    ) {
        let reference = run(&mut ReferenceEngine::new(&valid(&job)), &job);
        prop_assert_eq!(observable(&run_fast(&job)), observable(&reference));
    }

    #[test]
    fn batch_equals_single_runs(job in jobs(Shape::default()), seeds in proptest::collection::vec(any::<u64>(), 1..6)) {
        let stimuli: Vec<_> = seeds.iter().map(|&s| random_stimulus(s, &job.network, job.run.steps)).collect();
        let batch = BatchEngine::new(&job.network, &stimuli, &job.run, &Limits::default()).unwrap();
        let results = batch.run(2);
        prop_assert_eq!(results.len(), stimuli.len());
        for (stimulus, batched) in stimuli.iter().zip(&results) {
            // A batch is a network and its stimuli: no injected currents.
            let single = Job { stimulus: stimulus.clone(), currents: Vec::new(), ..job.clone() };
            prop_assert_eq!(observable(batched), observable(&run_fast(&single)));
        }
    }
}

proptest! {
    /// `ring_shift` is `(i + offset) mod n` for every offset, those whose sum with `i` would
    /// leave i64 included: every engine sends neuron i to the same neuron.
    #[test]
    fn ring_shift_is_the_mathematical_modulo_for_extreme_offsets(
        offset in prop_oneof![any::<i64>(), Just(i64::MAX), Just(i64::MIN), Just(i64::MAX - 1), Just(i64::MIN + 1)],
        size in 2u32..9,
    ) {
        let text = format!(
            r#"{{"format":1,"network":{{"populations":[
                {{"name":"src","size":{size},"model":"spike_source"}},
                {{"name":"dst","size":{size},"model":"lif","record":{{"spikes":true}}}}],
              "projections":[{{"pre":"src","post":"dst","receptor":"exc",
                "connector":{{"ring_shift":{{"offset":{offset},"weight":2,"delay":0}}}}}}]}},
              "stimulus":[{{"population":"src","generators":[{{"times":[{{"neuron":1,"steps":[0]}}]}}]}}],
              "run":{{"steps":3}}}}"#
        );
        let job = s2_proto::codec::job_from_json(&text).unwrap();
        let reference = run(&mut ReferenceEngine::new(&valid(&job)), &job);
        prop_assert_eq!(observable(&run_fast(&job)), observable(&reference));
        let expected = (1 + offset as i128).rem_euclid(size as i128) as u32;
        let fired: Vec<u32> = reference.spikes().filter(|s| s.population == 1).map(|s| s.neuron).collect();
        prop_assert_eq!(fired, vec![expected]);
    }
}

/// The sequence generator wakes resting blocks of its rotation and readout populations as the
/// activity travels: the case the fast engine's resting-block shortcut must get exactly right.
#[test]
fn fast_engine_equals_reference_on_the_sequence_generator() {
    use crate::seqgen::{design, SeqGenParams};
    for nodes in [4, 16, 130, 300] {
        let mut job = design(&SeqGenParams::sized(nodes, 1500)).unwrap().job;
        for pop in &mut job.network.populations[..4] {
            pop.record.voltages = s2_proto::VoltageRecord::All;
        }
        let reference = run(&mut ReferenceEngine::new(&valid(&job)), &job);
        // The small ones run the whole-network loop, the large ones the population loop.
        assert_eq!(FastEngine::new(&valid(&job)).runs_whole_network(), nodes <= 16, "N={nodes}");
        assert_eq!(observable(&run_fast(&job)), observable(&reference), "N={nodes}");
    }
}

/// Every step's spikes and the recorded voltages' bit patterns of a run that applies `inputs`
/// (arrival step, input) just before the arrival step runs.
fn stepped(job: &Job, inputs: &[(u32, s2_proto::live::Applied)]) -> Vec<(Vec<u32>, Vec<u32>)> {
    use crate::Engine;
    let mut engine = FastEngine::new(&valid(job));
    let mut pending = inputs.iter().peekable();
    (0..job.run.steps)
        .map(|step| {
            while let Some((_, input)) = pending.next_if(|(arrival, _)| *arrival <= step) {
                engine.apply(input).unwrap();
            }
            engine.step();
            let voltages = (0..job.network.populations.len()).map(|p| engine.voltage(p, 0).to_bits()).collect();
            (engine.fired().to_vec(), voltages)
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// MODEL.md's live-input law: a live run equals the batch run of its fold.
    #[test]
    fn a_live_run_equals_the_batch_run_of_its_fold(job in jobs(Shape::default()), seed in any::<u64>()) {
        let inputs = crate::testgen::random_live_inputs(seed, &job.network, job.run.steps);
        for (_, applied) in &inputs {
            prop_assert!(s2_proto::live::check(&job.network, applied, &Limits::default()).is_ok(), "{applied:?}");
        }
        let applied: Vec<_> = inputs.iter().map(|(_, a)| a.clone()).collect();
        let folded = s2_proto::live::fold(&job, &applied);
        prop_assert!(s2_proto::validate(&folded, &Limits::default()).is_ok());
        prop_assert_eq!(stepped(&job, &inputs), stepped(&folded, &[]));
        let reference = run(&mut ReferenceEngine::new(&valid(&folded)), &folded);
        prop_assert_eq!(observable(&run_fast(&folded)), observable(&reference));
    }
}

#[test]
fn a_late_input_is_refused_with_the_steps() {
    use crate::Engine;
    let job = crate::testgen::random_job(7, Shape::default());
    let mut engine = FastEngine::new(&valid(&job));
    engine.step();
    engine.step();
    let late = s2_proto::live::Applied {
        step: 1,
        input: s2_proto::live::EngineInput::Inject(s2_proto::live::Inject {
            population: "nowhere".into(),
            neurons: vec![0],
        }),
    };
    assert_eq!(engine.apply(&late).unwrap_err().to_string(), "input for step 1 arrived when step 2 was next: too late");
    let unknown = s2_proto::live::Applied { step: 5, ..late };
    assert_eq!(engine.apply(&unknown).unwrap_err(), crate::LiveError::NotASource("nowhere".into()));
}
