//! The image cache: a job whose network ran before reuses its mapping and rewrites only the
//! regions that differ, with results bit for bit those of a fresh run; a reboot, a fault or a
//! small limit makes it forget, never give stale memory.

use proptest::prelude::*;
use s2_board::cache::ImageCache;
use s2_board::host::{execute, load, run_job, BoardRun, HostError};
use s2_board::mapper::{MapOptions, StimulusMode};
use s2_board::server::{spawn, EmulatorHandle, Faults};
use s2_board::transceiver::{BoardError, Transceiver};
use s2_engine::seqgen::{design, SeqGenParams};
use s2_engine::testgen::{jobs, random_stimulus, Shape};
use s2_engine::{run, FastEngine};
use s2_proto::{Job, Limits, RunResult, ValidJob};
use std::time::Duration;

fn emulator() -> EmulatorHandle {
    spawn("127.0.0.1:0".parse().unwrap(), Faults::default()).expect("bind loopback")
}

fn valid(job: &Job) -> ValidJob {
    s2_proto::validate(job, &Limits::default()).unwrap()
}

fn observable(result: &RunResult) -> impl PartialEq + std::fmt::Debug {
    let voltages: Vec<_> = result.voltages.iter().map(|t| (t.population.clone(), t.neuron, t.bits())).collect();
    (result.batches.clone(), voltages, result.summary.spike_counts.clone())
}

fn on_board(board: &EmulatorHandle, cache: &mut ImageCache, job: &Job, options: &MapOptions) -> (RunResult, BoardRun) {
    let mut transceiver = Transceiver::open(board.addr()).unwrap();
    run_job(&mut transceiver, cache, &valid(job), options, None, &mut |_| {}).unwrap()
}

fn on_cpu(job: &Job) -> RunResult {
    run(&mut FastEngine::new(&valid(job)), job)
}

/// The N-node sequence generator with its stimulus shifted by `delay` steps and run `steps`.
fn seqgen(nodes: u32, steps: u32, delay: u32) -> Job {
    let mut job = design(&SeqGenParams::sized(nodes, steps)).unwrap().job;
    job.network.populations[0].record.voltages = s2_proto::VoltageRecord::All;
    for generator in job.stimulus.iter_mut().flat_map(|s| &mut s.generators) {
        if let s2_proto::Generator::Periodic(p) = generator {
            p.start += delay;
        }
    }
    job
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// One board and one cache for a random network under several stimuli and run lengths, in
    /// both stimulus modes: every run is the CPU's, whatever the cache kept from the one before.
    #[test]
    fn cached_runs_of_one_network_with_other_stimulus_equal_the_cpu(
        job in jobs(Shape { max_populations: 5, max_size: 40, max_projections: 7, max_steps: 60 }),
        variants in proptest::collection::vec((any::<u64>(), 1u32..80), 1..4),
    ) {
        let board = emulator();
        let mut cache = ImageCache::default();
        for stimulus in [StimulusMode::Procedural, StimulusMode::Stored] {
            let options = MapOptions { stimulus, ..MapOptions::default() };
            prop_assert_eq!(observable(&on_board(&board, &mut cache, &job, &options).0), observable(&on_cpu(&job)));
            for &(seed, steps) in &variants {
                let mut other = job.clone();
                other.run.steps = steps;
                other.stimulus = random_stimulus(seed, &job.network, steps);
                let (result, _) = on_board(&board, &mut cache, &other, &options);
                prop_assert_eq!(observable(&result), observable(&on_cpu(&other)), "seed {} steps {}", seed, steps);
            }
        }
        prop_assert!(cache.stats.mapping_hits >= 2 * variants.len() as u64, "{:?}", cache.stats);
    }
}

#[test]
fn a_second_job_of_the_same_network_writes_only_what_differs() {
    let board = emulator();
    let mut cache = ImageCache::default();
    let options = MapOptions::default();
    let first = seqgen(64, 300, 0);
    let (result, run) = on_board(&board, &mut cache, &first, &options);
    assert_eq!(observable(&result), observable(&on_cpu(&first)));
    assert_eq!(run.loaded.bytes_written, run.loaded.image_bytes, "nothing was on the board yet");
    // Other stimulus, and other stimulus with another run length.
    for second in [seqgen(64, 300, 7), seqgen(64, 500, 3)] {
        let (result, again) = on_board(&board, &mut cache, &second, &options);
        assert_eq!(observable(&result), observable(&on_cpu(&second)));
        assert!(
            // What changes is per PE (run length, recording addresses, programs), over 140 PEs.
            again.loaded.bytes_written * 8 < again.loaded.image_bytes,
            "a cache hit rewrites a small part: {:?}",
            again.loaded
        );
    }
    assert_eq!((cache.stats.mapping_hits, cache.stats.mapping_misses), (2, 1), "{:?}", cache.stats);
    // The same job again finds nothing to write but the recordings' bookkeeping.
    let (result, third) = on_board(&board, &mut cache, &first, &options);
    assert_eq!(observable(&result), observable(&on_cpu(&first)));
    assert!(third.loaded.bytes_written * 8 < third.loaded.image_bytes, "{:?}", third.loaded);
}

#[test]
fn a_reboot_invalidates_the_cache_and_the_next_load_writes_everything() {
    let board = emulator();
    let mut cache = ImageCache::default();
    let options = MapOptions::default();
    let job = seqgen(32, 200, 0);
    on_board(&board, &mut cache, &job, &options);
    board.reboot();
    std::thread::sleep(Duration::from_millis(20));
    let (result, run) = on_board(&board, &mut cache, &seqgen(32, 200, 5), &options);
    assert_eq!(observable(&result), observable(&on_cpu(&seqgen(32, 200, 5))));
    assert_eq!(run.loaded.bytes_written, run.loaded.image_bytes, "a rebooted board holds nothing");
    assert_eq!(cache.stats.invalidations, 1, "{:?}", cache.stats);
}

#[test]
fn a_board_that_lost_its_memory_after_loading_refuses_to_start() {
    let board = emulator();
    let mut cache = ImageCache::default();
    let job = valid(&seqgen(16, 100, 0));
    let mapping = cache.map(&job, &MapOptions::default()).unwrap();
    let mut transceiver = Transceiver::open(board.addr()).unwrap();
    load(&mut transceiver, &mapping, &mut cache).unwrap();
    board.reboot();
    std::thread::sleep(Duration::from_millis(20));
    let error = execute(&mut transceiver, &mapping, None, &|| false).unwrap_err();
    assert!(
        matches!(&error, HostError::Board(BoardError::Refused { message, .. }) if message.contains("memory was lost")),
        "{error}"
    );
}

#[test]
fn a_fault_forgets_what_the_board_holds() {
    let board = emulator();
    let mut cache = ImageCache::default();
    let options = MapOptions::default();
    let job = seqgen(16, 100, 0);
    on_board(&board, &mut cache, &job, &options);
    board.mute(true);
    let mut transceiver = Transceiver::open(board.addr()).unwrap();
    transceiver.retry.attempts = 2;
    run_job(&mut transceiver, &mut cache, &valid(&job), &options, None, &mut |_| {}).unwrap_err();
    assert_eq!(cache.stats.invalidations, 1, "{:?}", cache.stats);
    board.mute(false);
    let (result, run) = on_board(&board, &mut cache, &job, &options);
    assert_eq!(observable(&result), observable(&on_cpu(&job)));
    assert_eq!(run.loaded.bytes_written, run.loaded.image_bytes);
}

#[test]
fn the_cache_stays_within_its_limit() {
    let board = emulator();
    let options = MapOptions::default();
    let limit = 200 * 1024;
    let mut cache = ImageCache::new(limit);
    for nodes in [16, 24, 32, 48, 64, 96] {
        on_board(&board, &mut cache, &seqgen(nodes, 100, 0), &options);
        assert!(cache.bytes() <= limit, "{} > {limit} after N = {nodes}", cache.bytes());
    }
    // A cache of no bytes keeps nothing: every job maps and loads afresh, still correct.
    let mut none = ImageCache::new(0);
    for delay in [0, 4] {
        let job = seqgen(32, 100, delay);
        let (result, run) = on_board(&board, &mut none, &job, &options);
        assert_eq!(observable(&result), observable(&on_cpu(&job)));
        assert_eq!(run.loaded.bytes_written, run.loaded.image_bytes);
    }
    assert_eq!((none.stats.mapping_hits, none.bytes()), (0, 0));
}

#[test]
fn another_hosts_writes_make_the_cache_forget_and_a_start_refuse() {
    let board = emulator();
    let mut cache = ImageCache::default();
    let options = MapOptions::default();
    let job = seqgen(32, 200, 0);
    on_board(&board, &mut cache, &job, &options);
    // Another host (say `s2 board run` on the lab's board) writes into a PE's image.
    let mut other = Transceiver::open(board.addr()).unwrap();
    other.write_sram(0, 64, &[0xEE; 16]).unwrap();
    let (result, run) = on_board(&board, &mut cache, &job, &options);
    assert_eq!(observable(&result), observable(&on_cpu(&job)));
    assert_eq!(run.loaded.bytes_written, run.loaded.image_bytes, "nothing the other host may have touched is trusted");
    assert_eq!(cache.stats.invalidations, 1, "{:?}", cache.stats);
    // A write between a load and its start: the board refuses to start the changed image.
    let valid_job = valid(&job);
    let mapping = cache.map(&valid_job, &options).unwrap();
    let mut transceiver = Transceiver::open(board.addr()).unwrap();
    load(&mut transceiver, &mapping, &mut cache).unwrap();
    other.write_sram(0, 64, &[0xEE; 16]).unwrap();
    let error = execute(&mut transceiver, &mapping, None, &|| false).unwrap_err();
    assert!(
        matches!(&error, HostError::Board(BoardError::Refused { message, .. }) if message.contains("SRAM was written")),
        "{error}"
    );
}
