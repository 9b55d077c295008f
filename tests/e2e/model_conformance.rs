//! MODEL.md is complete enough to re-implement: `tests/conformance/model.py`, written from that
//! file alone, matches `s2 run` spike for spike and voltage bit for bit on random jobs.

use s2_e2e::{binary, root, run, scratch};
use s2_engine::testgen::{random_job, Shape};
use s2_proto::{codec, RunResult};
use std::process::Command;

#[test]
fn independent_python_implementation_matches_the_engines() {
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let dir = scratch("conformance");
    let shape = Shape { max_populations: 4, max_size: 8, max_projections: 6, max_steps: 60 };
    let mut spikes_seen = 0;
    for seed in 0..80u64 {
        let job = random_job(seed, shape);
        let job_path = dir.join(format!("job-{seed}.json"));
        std::fs::write(&job_path, codec::to_json(&job)).unwrap();
        let out = dir.join(format!("result-{seed}.json"));
        let ran = run(Command::new(binary("s2")).arg("run").arg(&job_path).arg("--out").arg(&out));
        assert!(ran.status.success(), "seed {seed}: {}", String::from_utf8_lossy(&ran.stderr));
        let result: RunResult = codec::from_json(&std::fs::read_to_string(&out).unwrap()).unwrap();

        let model = run(Command::new(&python).arg(root().join("tests/conformance/model.py")).arg(&job_path));
        assert!(
            model.status.success(),
            "seed {seed}: {python} failed (python 3 is needed for this test): {}",
            String::from_utf8_lossy(&model.stderr)
        );
        let expected: serde_json::Value = serde_json::from_slice(&model.stdout).unwrap();
        let engine_spikes: Vec<[u32; 3]> = result.spikes().map(|s| [s.step, s.population, s.neuron]).collect();
        let model_spikes: Vec<[u32; 3]> = serde_json::from_value(expected["spikes"].clone()).unwrap();
        assert_eq!(engine_spikes, model_spikes, "seed {seed}: spikes differ ({})", job_path.display());
        let model_voltages: Vec<(String, u32, Vec<u32>)> =
            serde_json::from_value(expected["voltages"].clone()).unwrap();
        let engine_voltages: Vec<(String, u32, Vec<u32>)> =
            result.voltages.iter().map(|t| (t.population.clone(), t.neuron, t.bits())).collect();
        assert_eq!(engine_voltages, model_voltages, "seed {seed}: voltages differ ({})", job_path.display());
        spikes_seen += engine_spikes.len();
    }
    assert!(spikes_seen > 1000, "the random jobs spike ({spikes_seen} spikes)");
}
