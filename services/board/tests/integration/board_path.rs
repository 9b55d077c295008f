//! The board path end to end: map → load over UDP → the emulator runs from its memory → read
//! back, compared with the fast CPU engine spike for spike and voltage bit for bit.

use proptest::prelude::*;
use s2_board::cache::ImageCache;
use s2_board::host::{run_job, run_packed, HostError};
use s2_board::mapper::{map, MapError, MapOptions, StimulusMode};
use s2_board::server::{spawn, EmulatorHandle, Faults};
use s2_board::transceiver::{BoardError, Transceiver};
use s2_engine::seqgen::{design, SeqGenParams};
use s2_engine::testgen::{jobs, Shape};
use s2_engine::{run, FastEngine};
use s2_proto::{Job, Limits, RunResult, ValidJob};
use std::time::Duration;

fn emulator(faults: Faults) -> EmulatorHandle {
    spawn("127.0.0.1:0".parse().unwrap(), faults).expect("bind loopback")
}

fn valid(job: &Job) -> ValidJob {
    s2_proto::validate(job, &Limits::default()).unwrap()
}

/// Spikes, voltage bit patterns, and the summary's counts (of unrecorded populations too).
fn observable(result: &RunResult) -> impl PartialEq + std::fmt::Debug {
    let voltages: Vec<_> = result.voltages.iter().map(|t| (t.population.clone(), t.neuron, t.bits())).collect();
    (result.batches.clone(), voltages, result.summary.spike_counts.clone())
}

fn on_board(board: &EmulatorHandle, job: &Job, stimulus: StimulusMode) -> Result<RunResult, HostError> {
    let mut transceiver = Transceiver::open(board.addr()).unwrap();
    let options = MapOptions { stimulus, ..MapOptions::default() };
    run_job(&mut transceiver, &mut ImageCache::default(), &valid(job), &options, None, &mut |_| {})
        .map(|(result, _)| result)
}

fn on_cpu(job: &Job) -> RunResult {
    run(&mut FastEngine::new(&valid(job)), job)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn random_jobs_run_on_the_board_as_on_the_cpu(job in jobs(Shape { max_populations: 5, max_size: 40, max_projections: 7, max_steps: 60 })) {
        let board = emulator(Faults::default());
        for mode in [StimulusMode::Procedural, StimulusMode::Stored] {
            let result = on_board(&board, &job, mode).unwrap();
            prop_assert_eq!(observable(&result), observable(&on_cpu(&job)));
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]

    /// Random jobs of different lengths packed into one chip run: each one's spikes, voltages
    /// and counts are bit for bit its CPU run's, so no spike or DRAM write reached across jobs.
    #[test]
    fn packed_random_jobs_each_run_as_alone(
        mix in proptest::collection::vec(jobs(Shape { max_populations: 4, max_size: 40, max_projections: 6, max_steps: 60 }), 2..5),
    ) {
        let board = emulator(Faults::default());
        let mut transceiver = Transceiver::open(board.addr()).unwrap();
        let valid: Vec<ValidJob> = mix.iter().map(valid).collect();
        let refs: Vec<&ValidJob> = valid.iter().collect();
        let mut cache = ImageCache::default();
        for stimulus in [StimulusMode::Procedural, StimulusMode::Stored] {
            let options = MapOptions { stimulus, spread: false, ..MapOptions::default() };
            let results = run_packed(&mut transceiver, &mut cache, &refs, &options).unwrap().expect("small jobs fit together");
            for (job, result) in mix.iter().zip(&results) {
                prop_assert_eq!(observable(result), observable(&on_cpu(job)));
            }
        }
    }
}

#[test]
fn jobs_that_do_not_fit_together_are_not_packed() {
    let board = emulator(Faults::default());
    let mut transceiver = Transceiver::open(board.addr()).unwrap();
    // Packed jobs take as few PEs as fit, as the board runner maps them.
    let options = MapOptions { spread: false, ..MapOptions::default() };
    let big = valid(&seqgen(2500, 100));
    let (small, alone) = (valid(&seqgen(16, 100)), on_cpu(&seqgen(16, 100)));
    let mut cache = ImageCache::default();
    let none = run_packed(&mut transceiver, &mut cache, &[&big, &big], &options).unwrap();
    assert!(none.is_none(), "two 80-PE jobs exceed the chip's 148 PEs");
    let both = run_packed(&mut transceiver, &mut cache, &[&big, &small], &options).unwrap().unwrap();
    assert_eq!(observable(&both[1]), observable(&alone));
}

fn seqgen(nodes: u32, steps: u32) -> Job {
    design(&SeqGenParams::sized(nodes, steps)).unwrap().job
}

#[test]
fn the_sequence_generator_is_bit_exact_on_the_board() {
    let board = emulator(Faults::default());
    for nodes in [5, 64, 300] {
        let mut job = seqgen(nodes, 600);
        job.network.populations[0].record.voltages = s2_proto::VoltageRecord::All;
        let result = on_board(&board, &job, StimulusMode::Procedural).unwrap();
        assert!(result.spikes().count() > 100, "N={nodes}");
        assert_eq!(observable(&result), observable(&on_cpu(&job)), "N={nodes}");
    }
}

#[test]
fn lossy_reordering_duplicating_network_still_gives_identical_results() {
    let faults = Faults {
        drop: 0.10,
        duplicate: 0.05,
        reorder: 0.05,
        delay: 0.02,
        delay_for: Duration::from_millis(5),
        corrupt: 0.02,
        seed: 7,
    };
    let board = emulator(faults);
    let job = seqgen(64, 400);
    let mut transceiver = Transceiver::open(board.addr()).unwrap();
    let (result, run) =
        run_job(&mut transceiver, &mut ImageCache::default(), &valid(&job), &MapOptions::default(), None, &mut |_| {})
            .unwrap();
    assert_eq!(observable(&result), observable(&on_cpu(&job)));
    assert!(run.transfer.retransmissions > 10, "faults were injected: {:?}", run.transfer);
}

#[test]
fn a_board_that_stops_answering_is_a_clear_error() {
    let board = emulator(Faults::default());
    board.mute(true);
    let mut transceiver = Transceiver::open(board.addr()).unwrap();
    transceiver.retry.attempts = 4;
    let error = transceiver.chip_info().unwrap_err();
    assert!(matches!(error, BoardError::Timeout { attempts: 4, .. }), "{error}");
}

#[test]
fn a_reboot_loses_memory_and_the_next_load_recovers() {
    let board = emulator(Faults::default());
    let job = seqgen(16, 300);
    let first = on_board(&board, &job, StimulusMode::Procedural).unwrap();
    board.reboot();
    std::thread::sleep(Duration::from_millis(20));
    let mut transceiver = Transceiver::open(board.addr()).unwrap();
    assert_eq!(transceiver.read_sram(0, 0, 4).unwrap(), vec![0; 4], "memory is gone after a reboot");
    assert_eq!(observable(&on_board(&board, &job, StimulusMode::Procedural).unwrap()), observable(&first));
}

#[test]
fn jobs_that_do_not_fit_fail_before_loading() {
    // 5000 steps of stored stimulus for a 4000-node generator cannot fit 148 PEs.
    let job = seqgen(4000, 5000);
    let error = map(&valid(&job), &MapOptions { stimulus: StimulusMode::Stored, ..MapOptions::default() }).unwrap_err();
    assert!(matches!(error, MapError::TooManyPes { .. } | MapError::OverBudget { .. }), "{error}");
    // One population larger than 148 PEs × 250 neurons.
    let mut huge = seqgen(5, 10);
    huge.network.populations.truncate(1);
    huge.network.populations[0].size = 148 * 250 + 1;
    huge.network.projections.clear();
    huge.stimulus.clear();
    let error = map(&valid(&huge), &MapOptions::default()).unwrap_err();
    assert!(matches!(error, MapError::TooManyPes { .. }), "{error}");
    // Weights the chip lacks are refused with the field path.
    let mut bad = seqgen(5, 10);
    if let s2_proto::Connector::OneToOne(w) = &mut bad.network.projections[0].connector {
        w.weight = 200;
    }
    // (The mapper takes only validated jobs: validation is where they are refused.)
    let error = s2_proto::validate(&bad, &Limits::default()).unwrap_err().to_string();
    assert!(error.contains("network.projections[0].connector.one_to_one.weight: 200 is outside int8"), "{error}");
}

#[test]
fn a_jobs_placement_caps_its_populations_neurons_per_pe_and_keeps_the_bits() {
    let mut job = seqgen(16, 200);
    let wta = job.network.populations[0].clone();
    let slices_of = |job: &Job, population: usize| {
        let mapping = map(&valid(job), &MapOptions { spread: false, ..MapOptions::default() }).unwrap();
        mapping
            .slices
            .iter()
            .filter(|s| s.population == population)
            .map(s2_board::mapper::Slice::len)
            .collect::<Vec<_>>()
    };
    assert_eq!(slices_of(&job, 0), [wta.size], "{} neurons fit one PE", wta.size);
    job.placement = vec![s2_proto::Placement { population: wta.name.clone(), max_neurons_per_pe: 10 }];
    let capped = slices_of(&job, 0);
    assert_eq!(capped.len() as u32, wta.size.div_ceil(10));
    assert!(capped.iter().all(|&n| n <= 10), "{capped:?}");
    let board = emulator(Faults::default());
    assert_eq!(observable(&on_board(&board, &job, StimulusMode::Procedural).unwrap()), observable(&on_cpu(&job)));
}

#[test]
fn an_overflowing_pe_names_the_pe_the_region_and_the_bytes() {
    // One neuron with 140 × 250 list synapses: its rows alone exceed a PE's SRAM, and a
    // population of one neuron cannot be split.
    let mut job = seqgen(5, 10);
    job.network.populations.truncate(1);
    job.network.populations[0].size = 1;
    job.network.populations.push(s2_proto::Population {
        name: "src".into(),
        size: 250,
        model: s2_proto::Model::SpikeSource,
        params: Default::default(),
        record: Default::default(),
    });
    let list: Vec<s2_proto::Synapse> =
        (0..250).map(|pre| s2_proto::Synapse { pre, post: 0, weight: 1, delay: 0 }).collect();
    job.network.projections = (0..140)
        .map(|_| s2_proto::Projection {
            pre: "src".into(),
            post: "wta".into(),
            receptor: s2_proto::Receptor::Exc,
            connector: s2_proto::Connector::List(list.clone()),
            weights: s2_proto::WeightFormat::Int8,
        })
        .collect();
    job.stimulus.clear();
    let error = map(&valid(&job), &MapOptions::default()).unwrap_err();
    let text = error.to_string();
    assert!(matches!(error, MapError::OverBudget { .. }), "{text}");
    assert!(
        text.starts_with("PE 0 (wta[0..1]): synapse rows region") && text.contains("over the 114688-byte SRAM budget"),
        "{text}"
    );
}

#[test]
fn sram_writes_share_datagrams_and_a_refused_piece_writes_nothing() {
    let board = emulator(Faults::default());
    let mut transceiver = Transceiver::open(board.addr()).unwrap();
    let data: Vec<u8> = (0..3000u32).map(|i| (i * 7 % 251) as u8).collect();
    // One large write in chunks and 400 small ones, each acknowledged with its CRC.
    let small: Vec<[u8; 3]> = (0..400u32).map(|k| [k as u8, (k >> 8) as u8, 0xA5]).collect();
    let mut writes: Vec<(u16, u32, &[u8])> = vec![(3, 100, &data)];
    writes.extend(small.iter().enumerate().map(|(k, bytes)| (4, 8 * k as u32, bytes.as_slice())));
    let before = transceiver.stats.requests;
    transceiver.write_srams(&writes).unwrap();
    assert!(transceiver.stats.requests - before < 8, "400 small pieces share datagrams");
    assert_eq!(transceiver.read_sram(3, 100, data.len()).unwrap(), data);
    for (k, bytes) in small.iter().enumerate().step_by(37) {
        assert_eq!(transceiver.read_sram(4, 8 * k as u32, 3).unwrap(), bytes.to_vec());
    }
    // A piece past the SRAM's end refuses its whole datagram: the piece before it is not written.
    let end = s2_board::chip::SRAM_BYTES_PER_PE as u32;
    let error = transceiver.write_srams(&[(5, 0, &[1, 2, 3]), (5, end - 2, &[9; 4])]).unwrap_err();
    assert!(matches!(error, BoardError::Refused { .. }), "{error}");
    assert_eq!(transceiver.read_sram(5, 0, 3).unwrap(), vec![0; 3]);
}
