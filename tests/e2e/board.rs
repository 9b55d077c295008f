//! The real `s2-board-emu` process behind `s2 board run`, against `s2 run` on the CPU.

use s2_e2e::{binary, root, run, scratch, start_board_emulator};
use s2_proto::{codec, RunResult};
use std::process::Command;

fn s2() -> Command {
    let mut command = Command::new(binary("s2"));
    command.current_dir(root());
    command
}

fn observable(result: &RunResult) -> impl PartialEq + std::fmt::Debug {
    let voltages: Vec<_> = result.voltages.iter().map(|t| (t.population.clone(), t.neuron, t.bits())).collect();
    (result.batches.clone(), voltages)
}

fn load(path: &std::path::Path) -> RunResult {
    codec::from_json(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn board_emulator_process_matches_the_cpu_twin_even_over_a_lossy_link() {
    let (_board, addr) =
        start_board_emulator(&["--drop", "0.1", "--reorder", "0.05", "--duplicate", "0.05", "--seed", "3"]);
    let dir = scratch("board_process");
    for example in ["examples/wta5.json", "examples/self_exciting.json"] {
        let (on_board, on_cpu) = (dir.join("board.json"), dir.join("cpu.json"));
        let output = run(s2().args(["board", "run", example, "--board", &addr, "--out"]).arg(&on_board));
        assert!(output.status.success(), "{example}: {}", String::from_utf8_lossy(&output.stderr));
        assert!(String::from_utf8_lossy(&output.stderr).contains("map "), "per-phase times are reported");
        let output = run(s2().args(["run", example, "--out"]).arg(&on_cpu));
        assert!(output.status.success());
        assert_eq!(observable(&load(&on_board)), observable(&load(&on_cpu)), "{example}");
    }
}

#[test]
fn board_map_reports_where_a_job_sits_or_which_population_does_not_fit() {
    let output = run(s2().args(["board", "map", "examples/wta5.json"]));
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let report: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(
        (&report["board"], &report["pes"], &report["populations"][0]["pes"]),
        (&"1".into(), &6.into(), &5.into())
    );
    // A population of 150 on a PE each: beyond one chip's 148 PEs, within a 2×2 board's.
    let mut job: serde_json::Value = serde_json::from_str(include_str!("../../examples/wta5.json")).unwrap();
    let big = serde_json::json!({"name": "big", "size": 150, "model": "lif", "params": {"theta": 1.0}});
    job["network"]["populations"].as_array_mut().unwrap().push(big);
    job["placement"] = serde_json::json!([{"population": "big", "max_neurons_per_pe": 1}]);
    let path = scratch("board_map").join("wide.json");
    std::fs::write(&path, job.to_string()).unwrap();
    let output = run(s2().args(["board", "map"]).arg(&path));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success() && stderr.contains("population big does not fit"), "{stderr}");
    let output = run(s2().args(["board", "map", "--chips", "2x2"]).arg(&path));
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let report: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!((&report["chips"], &report["populations"][2]["pes"]), (&2.into(), &150.into()));
}

#[test]
fn max_size_prints_the_curve_as_json() {
    let plot = s2_e2e::scratch("board_max_size").join("max-size.svg");
    let output = run(s2().args(["board", "max-size", "--steps", "150,5000", "--json", "--plot"]).arg(&plot));
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let rows: Vec<serde_json::Value> = serde_json::from_slice(&output.stdout).unwrap();
    let max = |steps: u64, stimulus: &str| {
        rows.iter().find(|r| r["steps"] == steps && r["stimulus"] == stimulus).unwrap()["max_nodes"].as_u64().unwrap()
    };
    // The paper's compiler reached 524 nodes at 150 steps and 35 at 5000 with stored stimulus.
    assert!(max(150, "stored") >= 524);
    assert!(max(5000, "stored") >= 35);
    assert!(max(5000, "procedural") >= 512);
    assert!(max(5000, "stored") < max(150, "stored"), "stored spikes cost memory: {rows:?}");
    let svg = std::fs::read_to_string(&plot).unwrap();
    assert!(svg.contains("paper: 524 at 150") && svg.contains("paper: 35 at 5000"), "{svg}");
}

#[test]
fn timing_and_an_export_from_the_command_line() {
    let dir = scratch("board_firmware");
    // The chip time per tick, from the PE program's instructions on an emulated Cortex-M4F.
    let output = run(s2()
        .args(["board", "run", "examples/wta5.json", "--timing", "--clock-mhz", "300", "--out"])
        .arg(dir.join("timed.json")));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    assert!(stderr.contains("every PE bit-exact on the Cortex-M4F") && stderr.contains("at 300 MHz"), "{stderr}");
    let output = run(s2().args(["board", "run", "examples/wta5.json", "--timing", "--board", "127.0.0.1:9"]));
    assert!(!output.status.success(), "--timing needs the in-process emulated board");

    // Export, run the export on the emulated board process, import: the CPU twin's result.
    let (_board, addr) = start_board_emulator(&[]);
    let export = dir.join("export");
    let _ = std::fs::remove_dir_all(&export);
    let output = run(s2().args(["board", "export", "examples/wta5.json"]).arg(&export));
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert!(String::from_utf8_lossy(&output.stdout).contains("No physical board has run"));
    let output = run(s2().args(["board", "run-export"]).arg(&export).args(["--board", &addr]));
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let (imported, on_cpu) = (dir.join("imported.json"), dir.join("cpu.json"));
    let output = run(s2().args(["board", "import-results"]).arg(&export).arg("--out").arg(&imported));
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert!(run(s2().args(["run", "examples/wta5.json", "--out"]).arg(&on_cpu)).status.success());
    assert_eq!(observable(&load(&imported)), observable(&load(&on_cpu)));
    assert_eq!(observable(&load(&dir.join("timed.json"))), observable(&load(&on_cpu)));
}

#[test]
fn a_board_of_four_chips_runs_a_network_too_large_for_one() {
    let (_board, addr) = start_board_emulator(&["--chips", "2x2"]);
    let output = run(s2().args(["board", "info", "--board", &addr]));
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let info = String::from_utf8_lossy(&output.stdout);
    assert!(info.contains("4 chips (2x2)") && info.contains("592 on the board"), "{info}");
    // One chip holds the sequence generator up to 4500 nodes: 5000 take PEs of several chips.
    let dir = scratch("board_chips");
    let job = s2_engine::seqgen::design(&s2_engine::seqgen::SeqGenParams::sized(5000, 300)).unwrap().job;
    let path = dir.join("seqgen-5000.json");
    std::fs::write(&path, codec::to_json_pretty(&job)).unwrap();
    let (on_board, on_cpu) = (dir.join("board.json"), dir.join("cpu.json"));
    let output = run(s2().args(["board", "run", "--board", &addr]).arg(&path).arg("--out").arg(&on_board));
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let report = String::from_utf8_lossy(&output.stderr);
    assert!(report.contains("on 2×2 chips; the chip-to-chip links carried"), "{report}");
    let output = run(s2().arg("run").arg(&path).arg("--out").arg(&on_cpu));
    assert!(output.status.success());
    assert_eq!(observable(&load(&on_board)), observable(&load(&on_cpu)));
    // The emulated board started in-process has one chip unless told otherwise.
    let output = run(s2().args(["board", "run"]).arg(&path));
    assert!(!output.status.success());
    let error = String::from_utf8_lossy(&output.stderr);
    assert!(error.contains("a board of one chip has 148 for users"), "{error}");
}

/// A neuron model is one definition (`Model::definition`) with one implementation per layer;
/// this names every other place a model must be registered, and fails when one lacks it: its
/// MODEL.md section, its code in LAYOUT.md and the PE program's model table, its Python builder,
/// and its example, which `s2 run` and `s2 board run` (the PE program on the emulated board)
/// run to the same bits.
#[test]
fn every_model_is_registered_everywhere() {
    let read = |path: &str| std::fs::read_to_string(root().join(path)).unwrap();
    let (spec, layout, firmware, python) = (
        read("proto/MODEL.md"),
        read("services/board/LAYOUT.md"),
        read("services/board/firmware/s2pe.c"),
        read("python/src/s2gate/spec.py"),
    );
    let (_board, addr) = start_board_emulator(&[]);
    let dir = scratch("every_model");
    for model in s2_proto::Model::ALL {
        let definition = model.definition();
        let name = definition.name;
        assert!(spec.contains(&format!("| `{name}` |")), "MODEL.md's table of models has no row for {name}");
        assert!(layout.contains(&format!("{} `{name}`", definition.code)), "LAYOUT.md has no code for {name}");
        let entry = format!("[MODEL_{}] = {{", name.to_uppercase());
        assert!(firmware.contains(&entry), "the PE program's model table has no entry {entry}");
        assert!(python.contains(&format!("def {name}(cls")), "the Python builders have no Population.{name}");
        let example = format!("examples/models/{name}.json");
        let job: s2_proto::Job = codec::job_from_json(&read(&example)).unwrap();
        assert!(job.network.populations.iter().any(|p| p.model == model), "{example} has no {name} population");
        let (on_board, on_cpu) = (dir.join(format!("{name}-board.json")), dir.join(format!("{name}-cpu.json")));
        let output = run(s2().args(["board", "run", &example, "--board", &addr, "--out"]).arg(&on_board));
        assert!(output.status.success(), "{example}: {}", String::from_utf8_lossy(&output.stderr));
        assert!(run(s2().args(["run", &example, "--out"]).arg(&on_cpu)).status.success(), "{example}");
        let (board, cpu) = (load(&on_board), load(&on_cpu));
        assert!(cpu.spikes().count() > 0, "{example} spikes");
        assert_eq!(observable(&board), observable(&cpu), "{example}");
    }
}
