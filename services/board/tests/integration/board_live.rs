//! The board's live path: spikes injected for a future tick and source programs silenced from a
//! tick on while the emulated chip runs paced, each tick's spikes streamed to the host — the same
//! run as the CPU twin's batch run of the folded job, spike for spike and voltage bit for bit.

use s2_board::cache::ImageCache;
use s2_board::host::{load, read, LiveEvent, LiveReceiver};
use s2_board::mapper::{map, MapOptions, Mapping};
use s2_board::protocol::RunState;
use s2_board::server::{spawn, Faults};
use s2_board::transceiver::{BoardError, Transceiver};
use s2_engine::seqgen::{design, names, SeqGenParams};
use s2_engine::{run, FastEngine};
use s2_proto::live::{fold, Applied, EngineInput, Inject, SetGenerators};
use s2_proto::{Job, Limits, RunResult, SpikeEvent, ValidJob};
use std::time::{Duration, Instant};

/// `job`, which the test made valid.
fn valid(job: &Job) -> ValidJob {
    s2_proto::validate(job, &Limits::default()).unwrap()
}

/// The routing keys of the PEs of population `name`, with their first neuron.
fn slices(job: &Job, mapping: &Mapping, name: &str) -> Vec<(u32, u32, u32)> {
    let p = job.population_index(name).unwrap();
    mapping
        .slices
        .iter()
        .zip(&mapping.images)
        .filter(|(s, _)| s.population == p)
        .map(|(s, image)| (image.routing_key, s.start, s.end))
        .collect()
}

fn observable(result: &RunResult) -> impl PartialEq + std::fmt::Debug {
    let voltages: Vec<_> = result.voltages.iter().map(|t| (t.population.clone(), t.neuron, t.bits())).collect();
    (result.batches.clone(), voltages)
}

#[test]
fn live_injections_and_silenced_sources_on_the_board_match_the_cpu_twins_fold() {
    let mut job = design(&SeqGenParams::sized(16, 1500)).unwrap().job;
    // Every membrane recorded: one modulatory spike more or less shows in the gain neurons.
    for p in job.network.populations.iter_mut().filter(|p| p.model != s2_proto::Model::SpikeSource) {
        p.record.voltages = s2_proto::VoltageRecord::All;
    }
    let mapping = map(&valid(&job), &MapOptions::default()).unwrap();
    let emulator = spawn("127.0.0.1:0".parse().unwrap(), Faults::default()).unwrap();
    let mut board = Transceiver::open(emulator.addr()).unwrap();
    load(&mut board, &mapping, &mut ImageCache::default()).unwrap();
    let mut live = LiveReceiver::register(&mut board).unwrap();
    let kick = slices(&job, &mapping, names::KICK);
    let ascending = slices(&job, &mapping, names::ASCENDING_DRIVE);
    let node = |n: u32| {
        kick.iter()
            .find(|(_, start, end)| (*start..*end).contains(&n))
            .map(|&(key, start, _)| (key, (n - start) as u8))
            .unwrap()
    };
    let mut applied = Vec::new();

    // Before the start: a kick of node 5 at tick 300.
    let (key, neuron) = node(5);
    assert_eq!(board.inject(Some(300), &[(key, vec![neuron])]).unwrap(), 300);
    applied.push(Applied {
        step: 300,
        input: EngineInput::Inject(Inject { population: names::KICK.into(), neurons: vec![5] }),
    });
    // The chip runs ticks up to the grant, then waits for the host.
    const GRANT: u32 = 620;
    board.grant(GRANT).unwrap();
    board.start(Some(Duration::from_micros(300))).unwrap();

    let mut streamed: Vec<SpikeEvent> = Vec::new();
    let (mut sent_live, started) = (false, Instant::now());
    let key_of: Vec<(u32, usize, u32)> = mapping
        .slices
        .iter()
        .zip(&mapping.images)
        .map(|(s, image)| (image.routing_key, s.population, s.start))
        .collect();
    loop {
        if let LiveEvent::Tick(tick, spikes) = live.next(Duration::from_millis(50)).unwrap() {
            for (key, neurons) in spikes {
                let &(_, population, start) = key_of.iter().find(|(k, ..)| *k == key).unwrap();
                streamed.extend(neurons.iter().map(|&n| SpikeEvent {
                    step: tick,
                    population: population as u32,
                    neuron: start + n as u32,
                }));
            }
            // Held at its grant: a kick of node 11 for the first tick not started — the one
            // the chip waits at — and the ascending drive silenced a little ahead; then the
            // rest of the run is granted.
            if tick >= GRANT && !sent_live {
                sent_live = true;
                let (key, neuron) = node(11);
                let at = board.inject(None, &[(key, vec![neuron])]).unwrap();
                assert_eq!(at, GRANT + 1, "an injection without a tick lands on the first tick not started");
                applied.push(Applied {
                    step: at,
                    input: EngineInput::Inject(Inject { population: names::KICK.into(), neurons: vec![11] }),
                });
                // On a tick where the drive (ISI 20 from 0) fires, so that one tick off would show.
                let silence_at = (tick + 80).div_ceil(20) * 20;
                let keys: Vec<u32> = ascending.iter().map(|&(key, ..)| key).collect();
                board.silence(silence_at, &keys).unwrap();
                applied.push(Applied {
                    step: silence_at,
                    input: EngineInput::SetGenerators(SetGenerators {
                        population: names::ASCENDING_DRIVE.into(),
                        generators: vec![],
                    }),
                });
                // A tick that has run is refused.
                match board.inject(Some(tick), &[(key, vec![neuron])]) {
                    Err(BoardError::Refused { message, .. }) => assert!(message.contains("late"), "{message}"),
                    other => panic!("a late injection: {other:?}"),
                }
                board.grant(u32::MAX).unwrap();
            }
        } else {
            // Quiet for a while: the run has ended, or the chip waits at its grant.
            let status = board.status().unwrap();
            if status.state != RunState::Running {
                assert_eq!(status.state, RunState::Done, "{status:?}");
                break;
            }
        }
        assert!(started.elapsed() < Duration::from_secs(30), "the live run did not end");
    }
    assert!(sent_live, "the run streamed its ticks");
    let result = read(&mut board, &job, &mapping, &mut |_| {}).unwrap();
    let folded = fold(&job, &applied);
    let twin = run(&mut FastEngine::new(&valid(&folded)), &folded);
    assert_eq!(observable(&result), observable(&twin));
    // The live inputs changed the run: it differs from the job's own.
    let unsteered = run(&mut FastEngine::new(&valid(&job)), &job);
    assert_ne!(result.batches, unsteered.batches);
    // What streamed live is what DRAM recorded.
    streamed.sort_by_key(|s| (s.step, s.population, s.neuron));
    let mut recorded: Vec<SpikeEvent> = result.spikes().copied().collect();
    recorded.sort_by_key(|s| (s.step, s.population, s.neuron));
    let missing: Vec<_> = recorded.iter().filter(|s| !streamed.contains(s)).map(|s| s.step).collect();
    let extra: Vec<_> = streamed.iter().filter(|s| !recorded.contains(s)).map(|s| s.step).collect();
    assert_eq!(streamed, recorded, "missing {missing:?} extra {extra:?}");
}

#[test]
fn a_waker_wakes_a_receiver_waiting_for_ticks() {
    let emulator = spawn("127.0.0.1:0".parse().unwrap(), Faults::default()).unwrap();
    let mut board = Transceiver::open(emulator.addr()).unwrap();
    let mut live = LiveReceiver::register(&mut board).unwrap();
    assert_eq!(live.next(Duration::from_millis(20)).unwrap(), LiveEvent::Quiet);
    let waker = live.waker().unwrap();
    let started = Instant::now();
    let waking = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(30));
        waker.wake();
    });
    assert_eq!(live.next(Duration::from_secs(20)).unwrap(), LiveEvent::Woken);
    assert!(started.elapsed() < Duration::from_secs(10), "woken, not timed out");
    waking.join().unwrap();
}

/// A host that stalls (a busy or virtual machine) reads the chip's live output late but loses
/// none of it: the whole run streams while the host sleeps, and every tick is there after.
#[test]
fn a_stalled_host_reads_every_tick_of_the_live_output_late() {
    // More ticks than a socket's default buffer holds, fewer than the receiver asks room for
    // even where the system grants it only twice its default.
    const TICKS: u32 = 300;
    let job = design(&SeqGenParams::sized(16, TICKS)).unwrap().job;
    let mapping = map(&valid(&job), &MapOptions::default()).unwrap();
    let emulator = spawn("127.0.0.1:0".parse().unwrap(), Faults::default()).unwrap();
    let mut board = Transceiver::open(emulator.addr()).unwrap();
    load(&mut board, &mapping, &mut ImageCache::default()).unwrap();
    let mut live = LiveReceiver::register(&mut board).unwrap();
    board.start(Some(Duration::from_micros(100))).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let mut ticks = Vec::new();
    while let LiveEvent::Tick(tick, _) = live.next(Duration::from_millis(200)).unwrap() {
        ticks.push(tick);
    }
    assert_eq!(board.status().unwrap().state, RunState::Done);
    assert_eq!(ticks.len(), TICKS as usize, "ticks lost while the host stalled");
    assert_eq!(ticks, (0..TICKS).collect::<Vec<u32>>());
}
