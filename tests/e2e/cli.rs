//! `s2 run` and `s2 validate`, started as real processes.

use s2_e2e::{binary, root, run, run_with_input, scratch};
use s2_proto::{codec, RunResult, RunSummary, StreamRecord};
use std::process::Command;
use std::time::Duration;

fn s2() -> Command {
    let mut command = Command::new(binary("s2"));
    command.current_dir(root());
    command
}

fn spike_steps(result: &RunResult, population: u32) -> Vec<u32> {
    result.spikes().filter(|s| s.population == population).map(|s| s.step).collect()
}

#[test]
fn self_exciting_example_fires_every_t_isi() {
    let dir = scratch("self_exciting");
    let out = dir.join("result.json");
    let output = run(s2().args(["run", "examples/self_exciting.json", "--out"]).arg(&out));
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let result: RunResult = codec::from_json(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(spike_steps(&result, 0), vec![1, 11, 21, 31, 41, 51]);
    assert_eq!(result.voltages.len(), 1);
}

#[test]
fn steps_override_ndjson_and_summary_json() {
    let dir = scratch("ndjson");
    let out = dir.join("result.ndjson");
    let plot = dir.join("raster.svg");
    let output = run(s2()
        .args(["run", "examples/wta5.json", "--steps", "120", "--format", "ndjson", "--summary-json", "--out"])
        .arg(&out)
        .arg("--plot")
        .arg(&plot));
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let summary: RunSummary = serde_json::from_slice(&output.stdout).expect("one JSON line on stdout");
    assert_eq!(summary.steps, 120);
    let records: Vec<StreamRecord> =
        std::fs::read_to_string(&out).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert!(matches!(records.first(), Some(StreamRecord::Header { .. })));
    assert!(matches!(records.last(), Some(StreamRecord::Summary(s)) if s.steps == 120));
    let batches: Vec<_> = records
        .iter()
        .filter_map(|r| match r {
            StreamRecord::Batch(b) => Some(b),
            _ => None,
        })
        .collect();
    assert_eq!(batches.iter().map(|b| b.seq).collect::<Vec<_>>(), vec![0, 1, 2]);
    assert_eq!(batches.last().unwrap().step_end, 120);
    let svg = std::fs::read_to_string(&plot).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("wta"));
}

#[test]
fn reference_and_fast_engines_agree_through_the_cli() {
    let dir = scratch("engines");
    let mut results = Vec::new();
    for engine in ["fast", "reference"] {
        let out = dir.join(format!("{engine}.json"));
        let output = run(s2().args(["run", "examples/wta5.json", "--engine", engine, "--out"]).arg(&out));
        assert!(output.status.success());
        let result: RunResult = codec::from_json(&std::fs::read_to_string(&out).unwrap()).unwrap();
        results.push(result);
    }
    assert_eq!(results[0].batches, results[1].batches);
    let bits = |r: &RunResult| r.voltages.iter().map(s2_proto::VoltageTrace::bits).collect::<Vec<_>>();
    assert_eq!(bits(&results[0]), bits(&results[1]));
}

#[test]
fn validate_reports_field_paths_and_fails() {
    let mut job: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root().join("examples/wta5.json")).unwrap()).unwrap();
    job["network"]["projections"][1]["connector"]["all_to_all"]["weight"] = 300.into();
    job["network"]["populations"][0]["params"]["theta"] = (-1.0).into();
    let output =
        run_with_input(s2().args(["validate", "-"]), Some(job.to_string().as_bytes()), Duration::from_secs(30));
    assert_eq!(output.status.code(), Some(2));
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.contains("network.projections[1].connector.all_to_all.weight: 300 is outside int8"), "{stdout}");
    assert!(stdout.contains("network.populations[0].params.theta: theta must be > 0, got -1"), "{stdout}");

    // `run` refuses the same job with the same messages and writes no result.
    let dir = scratch("invalid");
    let out = dir.join("never.json");
    let output = run_with_input(
        s2().args(["run", "-", "--out"]).arg(&out),
        Some(job.to_string().as_bytes()),
        Duration::from_secs(30),
    );
    assert!(!output.status.success());
    assert!(String::from_utf8_lossy(&output.stderr).contains("outside int8"));
    assert!(!out.exists());
}

#[test]
fn malformed_json_is_an_error_not_a_panic() {
    let output =
        run_with_input(s2().args(["run", "-"]), Some(b"{\"format\": 1, \"network\": ["), Duration::from_secs(30));
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.starts_with("error: parsing -"), "{stderr}");
    assert!(!stderr.contains("panicked"));
}

#[test]
fn every_example_is_valid() {
    for entry in std::fs::read_dir(root().join("examples")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "json") {
            let output = run(s2().arg("validate").arg(&path));
            assert!(output.status.success(), "{}: {}", path.display(), String::from_utf8_lossy(&output.stdout));
        }
    }
}

#[test]
fn seqgen_design_pipes_into_run_and_decodes_to_a_rotation() {
    let design = run(s2().args(["seqgen", "design", "--nodes", "8", "--steps", "2000"]));
    assert!(design.status.success(), "{}", String::from_utf8_lossy(&design.stderr));
    let dir = scratch("seqgen_pipe");
    let out = dir.join("result.json");
    let ran = run_with_input(s2().args(["run", "-", "--out"]).arg(&out), Some(&design.stdout), Duration::from_secs(60));
    assert!(ran.status.success(), "{}", String::from_utf8_lossy(&ran.stderr));
    let csv = dir.join("trajectory.csv");
    let plot = dir.join("polar.svg");
    let decoded = run(s2().args(["seqgen", "decode"]).arg(&out).arg("--csv").arg(&csv).arg("--plot").arg(&plot));
    assert!(decoded.status.success(), "{}", String::from_utf8_lossy(&decoded.stderr));
    assert!(String::from_utf8_lossy(&decoded.stdout).contains("rotation Ascending"));
    let rows = std::fs::read_to_string(&csv).unwrap();
    assert!(rows.starts_with("step_start,step_end,node,phi,rate,r,x,y\n") && rows.lines().count() > 20);
    let polar = std::fs::read_to_string(&plot).unwrap();
    assert!(polar.contains("coloured by time") && polar.contains("r 0.5") && polar.contains("90°"), "{polar}");
    // Figures as PNG too, voltages with their own plot.
    let (png, voltages) = (dir.join("raster.png"), dir.join("voltages.svg"));
    let recorded = run(s2().args(["seqgen", "design", "--nodes", "5", "--steps", "300", "--record-voltages"]));
    let ran = run_with_input(
        s2().args(["run", "-", "--plot"]).arg(&png).arg("--plot-voltages").arg(&voltages),
        Some(&recorded.stdout),
        Duration::from_secs(60),
    );
    assert!(ran.status.success(), "{}", String::from_utf8_lossy(&ran.stderr));
    assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG\r\n\x1a\n"), "a PNG");
    let voltages = std::fs::read_to_string(&voltages).unwrap();
    assert!(voltages.contains("wta[4]") && voltages.contains(">step<"), "{voltages}");
    // The NDJSON records of the same run decode to the same trajectory.
    let records = dir.join("result.ndjson");
    let ran = run_with_input(
        s2().args(["run", "-", "--format", "ndjson", "--out"]).arg(&records),
        Some(&design.stdout),
        Duration::from_secs(60),
    );
    assert!(ran.status.success(), "{}", String::from_utf8_lossy(&ran.stderr));
    let from_records = run(s2().args(["seqgen", "decode"]).arg(&records));
    assert!(from_records.status.success(), "{}", String::from_utf8_lossy(&from_records.stderr));
    assert_eq!(from_records.stdout, decoded.stdout);
    // Run past its designed length, the job's drives stop: the command says so.
    let longer =
        run_with_input(s2().args(["run", "-", "--steps", "2500"]), Some(&design.stdout), Duration::from_secs(60));
    assert!(longer.status.success());
    let warning = String::from_utf8_lossy(&longer.stderr);
    assert!(warning.contains("warning: --steps 2500 runs past the job's 2000 steps"), "{warning}");
}

#[test]
fn seqgen_design_meets_a_wanted_dwell_and_refuses_one_out_of_reach() {
    let design = run(s2().args(["seqgen", "design", "--nodes", "16", "--steps", "5000", "--dwell", "13.4"]));
    assert!(design.status.success(), "{}", String::from_utf8_lossy(&design.stderr));
    let dir = scratch("seqgen_dwell");
    let out = dir.join("result.json");
    let ran = run_with_input(s2().args(["run", "-", "--out"]).arg(&out), Some(&design.stdout), Duration::from_secs(60));
    assert!(ran.status.success(), "{}", String::from_utf8_lossy(&ran.stderr));
    let result: RunResult = codec::from_json(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let trajectory = s2_engine::seqgen::decode(&result, 16, None).unwrap();
    let dwells: Vec<f64> =
        trajectory.dwells.iter().filter(|d| d.complete && d.start >= 1250).map(|d| d.len() as f64).collect();
    let mean = dwells.iter().sum::<f64>() / dwells.len() as f64;
    assert!((mean - 13.4).abs() <= 0.05 * 13.4, "wanted 13.4 steps per dwell, got {mean:.2}");

    let refused = run(s2().args(["seqgen", "design", "--nodes", "16", "--dwell", "3"]));
    assert_eq!(refused.status.code(), Some(1));
    let message = String::from_utf8_lossy(&refused.stderr);
    assert!(message.contains("dwell: 3 steps is outside the reachable dwells"), "{message}");
}

#[test]
fn s2_live_refuses_http_and_says_when_its_url_goes_unused() {
    let out = run(s2().args(["live", "examples/wta5.json", "--token", "t", "--via", "http"]));
    assert_eq!(out.status.code(), Some(1));
    let message = String::from_utf8_lossy(&out.stderr);
    assert!(message.contains("s2 live streams over zenoh"), "{message}");
    // A URL without --out is said to go unused (the command then fails to reach zenoh here).
    let out = run(s2()
        .args(["live", "examples/wta5.json", "--token", "t", "--zenoh", "tcp/127.0.0.1:9"])
        .env("S2_URL", "http://127.0.0.1:9"));
    let message = String::from_utf8_lossy(&out.stderr);
    assert!(message.contains("S2_URL is used only to fetch an --out result"), "{message}");
}

#[test]
fn seqgen_fit_writes_a_fitted_job_and_reports_the_mse() {
    let dir = scratch("seqgen_fit");
    let (job, plot) = (dir.join("fitted.json"), dir.join("fit.svg"));
    let output = run(s2()
        .args(["seqgen", "fit", "--shape", "rose:5", "--nodes", "16", "--steps", "2400", "--out"])
        .arg(&job)
        .arg("--plot")
        .arg(&plot));
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let notes = String::from_utf8_lossy(&output.stderr);
    let mse: f64 = notes.split("MSE ").nth(1).and_then(|s| s.split_whitespace().next()).unwrap().parse().unwrap();
    assert!(mse < 0.01, "{notes}");
    let fitted = codec::job_from_json(&std::fs::read_to_string(&job).unwrap()).unwrap();
    let readout_drive = fitted.stimulus.iter().find(|s| s.population == "readout_drive").unwrap();
    assert!(matches!(&readout_drive.generators[0], s2_proto::Generator::Periodic(p) if p.isi.array_len() == Some(16)));
    let svg = std::fs::read_to_string(&plot).unwrap();
    assert!(svg.contains("stroke-dasharray"), "the target is drawn dashed");

    // Without --out the job alone goes to standard output, so it can be piped into `s2 run -`.
    let piped = run(s2().args(["seqgen", "fit", "--shape", "circle", "--nodes", "8", "--steps", "1200"]));
    assert!(piped.status.success(), "{}", String::from_utf8_lossy(&piped.stderr));
    codec::job_from_json(&String::from_utf8_lossy(&piped.stdout)).expect("standard output is the job alone");

    let bad = run(s2().args(["seqgen", "fit", "--shape", "star:3"]));
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("expected circle, rose:PETALS, harmonic:K,A"));
}
