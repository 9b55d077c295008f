//! The PE program cross-compiled for the Cortex-M4F and run on QEMU's mps2-an386: every
//! hardware-layer call (each spike sent, each DRAM word of spike bits and voltages, the live
//! output) equals the native build's in the emulator, on the PEs of random jobs, the sequence
//! generator and a live run; the Arm build fits the SRAM the mapper reserves for it and holds no
//! fused multiply-add.
//!
//! Needs the Debian packages `s2_board::m4::PACKAGES` (the README's test command installs them);
//! without them these tests fail, naming the packages.

use s2_board::cache::ImageCache;
use s2_board::chip::{FIRMWARE_CODE_BYTES, FIRMWARE_STACK_BYTES};
use s2_board::firmware::PeTrace;
use s2_board::host::{load, read, run_job};
use s2_board::m4::{Firmware, Timing};
use s2_board::mapper::{map, MapOptions, StimulusMode};
use s2_board::server::{spawn, EmulatorHandle, Faults};
use s2_board::transceiver::Transceiver;
use s2_engine::seqgen::{design, names, SeqGenParams};
use s2_engine::testgen::{jobs, Shape};
use s2_engine::{run, FastEngine};
use s2_proto::{Job, Limits, ValidJob};
use std::sync::OnceLock;
use std::time::Duration;

fn valid(job: &Job) -> ValidJob {
    s2_proto::validate(job, &Limits::default()).unwrap()
}

/// The Arm build, made once for all tests of this file.
fn firmware() -> &'static Firmware {
    static BUILD: OnceLock<Firmware> = OnceLock::new();
    BUILD.get_or_init(|| {
        let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("firmware");
        Firmware::build(&dir).unwrap_or_else(|e| panic!("{e}"))
    })
}

fn traced_emulator() -> EmulatorHandle {
    let emulator = spawn("127.0.0.1:0".parse().unwrap(), Faults::default()).unwrap();
    emulator.record_traces();
    emulator
}

/// Run `job` on a traced emulator; its PE traces, checked against the CPU twin on the way.
fn traces_of(job: &Job, stimulus: StimulusMode) -> Vec<PeTrace> {
    traces_mapped(job, &MapOptions { stimulus, ..MapOptions::default() })
}

/// `traces_of`, mapped by `options`.
fn traces_mapped(job: &Job, options: &MapOptions) -> Vec<PeTrace> {
    traced_run(job, options).1
}

/// `job`'s board run and its PE traces, checked against the CPU twin on the way.
fn traced_run(job: &Job, options: &MapOptions) -> (s2_board::host::BoardRun, Vec<PeTrace>) {
    let emulator = traced_emulator();
    let mut board = Transceiver::open(emulator.addr()).unwrap();
    let (result, ran) =
        run_job(&mut board, &mut ImageCache::default(), &valid(job), options, None, &mut |_| {}).unwrap();
    assert_eq!(result.batches, run(&mut FastEngine::new(&valid(job)), job).batches);
    (ran, emulator.take_traces())
}

/// Replay on the Cortex-M4F and compare every call with the native run's.
fn assert_bit_exact_on_m4(traces: &[PeTrace]) -> Timing {
    assert!(!traces.is_empty());
    let m4 = firmware().run(traces, Duration::from_secs(120)).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(m4.instructions_per_count, 40, "SysTick at 25 MHz under -icount shift=0");
    for (trace, pe) in traces.iter().zip(&m4.pes) {
        assert_eq!(pe.pe, trace.pe);
        assert_eq!(pe.boot, Ok(()), "PE {}", trace.pe);
        assert_eq!(pe.ticks.len(), trace.ticks.len(), "PE {}", trace.pe);
        for (tick, (arm, native)) in pe.ticks.iter().zip(&trace.ticks).enumerate() {
            assert_eq!(arm, native, "PE {} tick {tick}: the Arm build differs from the native one", trace.pe);
        }
        assert_eq!(trace.replay().unwrap(), trace.ticks, "a native replay of the trace gives the run again");
    }
    Timing::of(traces, &m4)
}

#[test]
fn the_arm_build_fits_its_reserve_and_has_no_fused_multiply_add() {
    let size = firmware().size().unwrap();
    println!("PE program on the Cortex-M4F: {size:?}, {} bytes in all", size.total());
    assert!(size.code + size.data + size.bss <= FIRMWARE_CODE_BYTES, "{size:?} over {FIRMWARE_CODE_BYTES}");
    assert!(size.stack <= FIRMWARE_STACK_BYTES, "{size:?} over {FIRMWARE_STACK_BYTES}");
    assert!(size.code > 1000, "the size is measured: {size:?}");
    assert_eq!(firmware().fused_multiply_adds().unwrap(), Vec::<String>::new());
    assert!(firmware().object().is_file());
}

#[test]
fn random_jobs_run_bit_exact_on_the_cortex_m4f() {
    use proptest::strategy::{Strategy, ValueTree};
    use proptest::test_runner::{Config, TestRunner};
    let mut runner = TestRunner::new_with_rng(
        Config::default(),
        proptest::test_runner::TestRng::deterministic_rng(proptest::test_runner::RngAlgorithm::ChaCha),
    );
    let strategy = jobs(Shape { max_populations: 5, max_size: 40, max_projections: 7, max_steps: 60 });
    let mut traces = Vec::new();
    for case in 0..24 {
        let job = strategy.new_tree(&mut runner).unwrap().current();
        let stimulus = if case % 2 == 0 { StimulusMode::Procedural } else { StimulusMode::Stored };
        traces.extend(traces_of(&job, stimulus));
    }
    // Every kind of PE and row occurs among them (the generator makes all of them).
    assert!(traces.len() > 50, "{} PEs", traces.len());
    assert_bit_exact_on_m4(&traces);
}

#[test]
fn the_sequence_generator_runs_bit_exact_on_the_cortex_m4f() {
    let mut job = design(&SeqGenParams::sized(64, 300)).unwrap().job;
    for p in job.network.populations.iter_mut().filter(|p| p.model != s2_proto::Model::SpikeSource) {
        p.record.voltages = s2_proto::VoltageRecord::All;
    }
    let (ran, traces) = traced_run(&job, &MapOptions::default());
    let timing = assert_bit_exact_on_m4(&traces);
    assert!(timing.mean_slowest() > 200.0, "{timing:?}");
    assert!(timing.per_packet().is_some());
    // Every board result's predicted time per tick (`budget`, from what each PE did) is what
    // the Cortex-M4F counts, within a fifth on average.
    let clock = s2_board::budget::PeClock::default();
    let counted_us = clock.seconds(timing.mean_slowest()) * 1e6;
    let chip = ran.chip;
    assert!((chip.mean_us / counted_us - 1.0).abs() < 0.2, "predicted {chip:?}, counted {counted_us:.2} µs");
    assert_eq!((chip.tick_us, chip.overruns), (1000.0, 0));
}

#[test]
fn a_live_run_with_injections_and_silences_runs_bit_exact_on_the_cortex_m4f() {
    let job = design(&SeqGenParams::sized(16, 400)).unwrap().job;
    let mapping = map(&valid(&job), &MapOptions::default()).unwrap();
    let emulator = traced_emulator();
    let mut board = Transceiver::open(emulator.addr()).unwrap();
    load(&mut board, &mapping, &mut ImageCache::default()).unwrap();
    let p = job.population_index(names::KICK).unwrap();
    let kick = mapping.slices.iter().zip(&mapping.images).find(|(s, _)| s.population == p).unwrap().1.routing_key;
    let drive = job.population_index(names::ASCENDING_DRIVE).unwrap();
    let drives: Vec<u32> = mapping
        .slices
        .iter()
        .zip(&mapping.images)
        .filter(|(s, _)| s.population == drive)
        .map(|(_, image)| image.routing_key)
        .collect();
    board.inject(Some(120), &[(kick, vec![5, 6])]).unwrap();
    board.inject(Some(250), &[(kick, vec![11])]).unwrap();
    board.silence(200, &drives).unwrap();
    s2_board::host::execute(&mut board, &mapping, None, &|| false).unwrap();
    let result = read(&mut board, &job, &mapping, &mut |_| {}).unwrap();
    assert!(result.spikes().count() > 50);
    let traces = emulator.take_traces();
    let events: Vec<_> = traces.iter().flat_map(|t| &t.events).collect();
    assert!(events.iter().any(|e| matches!(e, s2_board::firmware::Event::Inject(_))));
    assert!(events.iter().any(|e| matches!(e, s2_board::firmware::Event::Silence(200))));
    assert_bit_exact_on_m4(&traces);
}

#[test]
fn an_export_runs_on_the_emulated_board_and_imports_to_the_cpu_twins_result() {
    let mut job = design(&SeqGenParams::sized(16, 200)).unwrap().job;
    job.network.populations[0].record.voltages = s2_proto::VoltageRecord::All;
    let dir = std::env::temp_dir().join(format!("s2gate-export-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let options = MapOptions { stimulus: StimulusMode::Stored, ..MapOptions::default() };
    let description = s2_board::export::export(&valid(&job), &options, &dir).unwrap();
    for file in ["board.json", "routing.json", "job.json", "firmware/build/s2pe.o", "firmware/PORTING.md"] {
        assert!(dir.join(file).is_file(), "{file}");
    }
    assert_eq!(description.pes.len(), map(&valid(&job), &options).unwrap().images.len());
    assert!(description.note.contains("No physical board"));
    // Nothing read back yet: the import says which file is missing.
    let error = s2_board::export::import_results(&dir).unwrap_err().to_string();
    assert!(error.contains("results/pe-"), "{error}");

    let emulator = spawn("127.0.0.1:0".parse().unwrap(), Faults::default()).unwrap();
    let mut board = Transceiver::open(emulator.addr()).unwrap();
    s2_board::export::run_export(&mut board, &dir).unwrap();
    let result = s2_board::export::import_results(&dir).unwrap();
    let cpu = run(&mut FastEngine::new(&valid(&job)), &job);
    assert_eq!(result.batches, cpu.batches);
    let bits = |r: &s2_proto::RunResult| r.voltages.iter().map(s2_proto::VoltageTrace::bits).collect::<Vec<_>>();
    assert_eq!(bits(&result), bits(&cpu));
    assert_eq!(result.summary.spike_counts, cpu.summary.spike_counts);

    // A region read back short, and a memory file that is not the job's, are refused by name.
    let region = &description.read_back[0];
    let full = std::fs::read(dir.join(&region.file)).unwrap();
    std::fs::write(dir.join(&region.file), &full[..full.len() - 4]).unwrap();
    let error = s2_board::export::import_results(&dir).unwrap_err().to_string();
    assert!(error.contains(&region.file) && error.contains("bytes"), "{error}");
    let pe = &description.pes[0];
    let mut image = std::fs::read(dir.join(&pe.file)).unwrap();
    image[100] ^= 1;
    std::fs::write(dir.join(&pe.file), image).unwrap();
    let error = s2_board::export::import_results(&dir).unwrap_err().to_string();
    assert!(error.contains(&pe.file), "{error}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Every membrane model on the Cortex-M4F, bit-exact, with each model's cost: the instructions
/// of a neuron update (a PE's tick over its neurons), printed for PERFORMANCE.md and held to the
/// mapper's `budget`.
#[test]
fn every_model_runs_bit_exact_on_the_cortex_m4f_and_has_its_cost() {
    use s2_proto::{Model, Population, Record, Reset, VoltageRecord};
    let models: Vec<Model> = Model::ALL.into_iter().filter(|m| m.definition().has_membrane()).collect();
    let populations = models
        .iter()
        .enumerate()
        .map(|(k, &model)| {
            let mut params = s2_engine::testgen::busy_params(model);
            if model.definition().params.contains(&s2_proto::model::Param::Reset) {
                params.reset = [Reset::VReset, Reset::Subtract][k % 2];
            }
            Population {
                name: model.name().into(),
                size: 250,
                model,
                params,
                record: Record { spikes: true, voltages: VoltageRecord::None },
            }
        })
        .collect();
    let job = Job {
        format: s2_proto::FORMAT_VERSION,
        name: "every model".into(),
        network: s2_proto::Network { populations, projections: Vec::new() },
        stimulus: Vec::new(),
        run: s2_proto::RunSettings { steps: 100, batch_steps: 50 },
        placement: Vec::new(),
        currents: Vec::new(),
    };
    // Each population on a PE of its own, so that the PE's fixed cost is spread over 250.
    let traces = traces_mapped(&job, &MapOptions { spread: false, ..MapOptions::default() });
    let timing = assert_bit_exact_on_m4(&traces);
    let costs: Vec<_> = timing.per_neuron_update().collect();
    assert_eq!(costs.iter().map(|(m, _)| *m).collect::<Vec<_>>(), models, "every model's PEs were timed");
    for (model, per_update) in costs {
        println!("{}: {per_update:.1} instructions per neuron update on the Cortex-M4F", model.name());
        // The mapper's cost table (`budget`) is this program's, within a fifth.
        let budgeted = s2_board::budget::neuron_update(model) as f64;
        assert!((per_update / budgeted - 1.0).abs() < 0.2, "{}: {per_update} against {budgeted}", model.name());
    }
}

/// Injected currents on the Cortex-M4F, bit-exact, with their cost: a PE of 250 `lif` neurons
/// without currents, with a step current into one neuron (what having currents costs), into
/// every neuron, a sine and a noise into every neuron; the instructions per neuron and tick above
/// the first, printed for PERFORMANCE.md and held to the mapper's `budget`.
#[test]
fn injected_currents_run_bit_exact_on_the_cortex_m4f_and_have_their_cost() {
    use s2_proto::{
        CurrentChange, CurrentInjection, CurrentSource, Model, NoiseCurrent, Population, Record, SineCurrent,
        VoltageRecord,
    };
    let steps = CurrentSource::Steps(vec![CurrentChange { step: 5, amplitude: 0.25 }]);
    let sine = CurrentSource::Sine(SineCurrent {
        amplitude: 0.3,
        offset: 0.1,
        frequency: 1 << 27,
        phase: 0,
        start: 0,
        stop: None,
    });
    let noise =
        CurrentSource::Noise(NoiseCurrent { mean: 0.1, stdev: 0.3, seed: 5, interval: 1, start: 0, stop: None });
    let into = |source: &CurrentSource, neurons: Option<Vec<u32>>| {
        vec![CurrentInjection { population: "cells".into(), neurons, source: source.clone() }]
    };
    let cases = [
        ("none", Vec::new()),
        ("steps into one neuron", into(&steps, Some(vec![0]))),
        ("steps", into(&steps, None)),
        ("sine", into(&sine, None)),
        ("noise", into(&noise, None)),
    ];
    let mut costs = Vec::new();
    for (name, currents) in cases {
        let population = Population {
            name: "cells".into(),
            size: 250,
            model: Model::Lif,
            params: s2_engine::testgen::busy_params(Model::Lif),
            record: Record { spikes: true, voltages: VoltageRecord::All },
        };
        let job = Job {
            format: s2_proto::FORMAT_VERSION,
            name: name.into(),
            network: s2_proto::Network { populations: vec![population], projections: Vec::new() },
            stimulus: Vec::new(),
            run: s2_proto::RunSettings { steps: 100, batch_steps: 50 },
            placement: Vec::new(),
            currents,
        };
        let traces = traces_mapped(&job, &MapOptions { spread: false, ..MapOptions::default() });
        let (_, per_update) = assert_bit_exact_on_m4(&traces).per_neuron_update().next().unwrap();
        costs.push((name, per_update));
    }
    let plain = costs[0].1;
    let budget = [
        s2_board::budget::CURRENT_NEURON,
        s2_board::budget::CURRENT_NEURON + s2_board::budget::CURRENT_TARGET,
        s2_board::budget::CURRENT_NEURON + s2_board::budget::CURRENT_TARGET,
        s2_board::budget::CURRENT_NEURON + s2_board::budget::CURRENT_NOISE_TARGET,
    ];
    let added: Vec<(&str, f64, u64)> =
        costs[1..].iter().zip(budget).map(|(&(name, cost), budgeted)| (name, cost - plain, budgeted)).collect();
    for (name, added, _) in &added {
        println!("currents, {name}: {added:.1} instructions per neuron and tick on the Cortex-M4F");
    }
    for (name, added, budgeted) in added {
        assert!((added / budgeted as f64 - 1.0).abs() < 0.25, "{name}: {added} against {budgeted}");
    }
}
