//! Nanoseconds per neuron update of each neuron model, in the fast engine and the reference
//! engine (the baseline, in the same run): one population of the model, its neurons driven by
//! their bias to fire every few steps from different starting voltages (an active population:
//! no block rests, and no common state stands for the neurons), each model alone.
//!
//! `cargo bench -p s2-engine --features testgen --bench models` (add `-- --quick` for fewer runs).

use s2_engine::testgen::busy_params;
use s2_engine::{Engine, FastEngine, ReferenceEngine};
use s2_proto::{validate, Job, Limits, Model, Network, PerNeuron, Population, Record, RunSettings, ValidJob};
use std::time::Instant;

const NEURONS: u32 = 1024;
const STEPS: u32 = 2000;

fn job(model: Model) -> ValidJob {
    let mut params = busy_params(model);
    let (low, high) = if model == Model::Izhikevich { (-70.0, -60.0) } else { (0.0, 1.0) };
    params.v_init = PerNeuron::Each((0..NEURONS).map(|i| low + (high - low) * i as f32 / NEURONS as f32).collect());
    let population = Population { name: "p".into(), size: NEURONS, model, params, record: Record::default() };
    let job = Job {
        format: s2_proto::FORMAT_VERSION,
        name: model.name().into(),
        network: Network { populations: vec![population], projections: Vec::new() },
        stimulus: Vec::new(),
        run: RunSettings { steps: STEPS, batch_steps: 100 },
        placement: Vec::new(),
        currents: Vec::new(),
    };
    validate(&job, &Limits::default()).expect("the bench's jobs are valid")
}

/// Median over `runs` of the ns per neuron update of a whole run.
fn ns_per_update(runs: usize, make: impl Fn() -> Box<dyn Engine>) -> f64 {
    let mut samples: Vec<f64> = (0..runs)
        .map(|_| {
            let mut engine = make();
            let started = Instant::now();
            for _ in 0..STEPS {
                engine.step();
                std::hint::black_box(engine.fired());
            }
            started.elapsed().as_secs_f64() * 1e9 / (STEPS as f64 * NEURONS as f64)
        })
        .collect();
    samples.sort_by(f64::total_cmp);
    samples[samples.len() / 2]
}

fn main() {
    let runs = if std::env::args().any(|a| a == "--quick") { 3 } else { 9 };
    println!("ns per neuron update, {NEURONS} neurons for {STEPS} steps (median of {runs} runs)");
    println!("{:>12} {:>10} {:>10} {:>9}", "model", "fast ns", "ref ns", "ref/fast");
    for model in Model::ALL.into_iter().filter(|m| m.definition().has_membrane()) {
        let job = job(model);
        let fast = ns_per_update(runs, || Box::new(FastEngine::new(&job)));
        let reference = ns_per_update(runs, || Box::new(ReferenceEngine::new(&job)));
        println!("{:>12} {fast:>10.2} {reference:>10.2} {:>9.1}", model.name(), reference / fast);
    }
}
