//! The board's live path: spikes injected for a future tick and source programs silenced from a
//! tick on while the emulated chip runs paced, each tick's spikes streamed to the host — the same
//! run as the CPU twin's batch run of the folded job, spike for spike and voltage bit for bit.

use s2_board::host::{load, read, LiveReceiver};
use s2_board::mapper::{map, MapOptions, Mapping};
use s2_board::protocol::RunState;
use s2_board::server::{spawn, Faults};
use s2_board::transceiver::{BoardError, Transceiver};
use s2_proto::live::{fold, Applied, EngineInput};
use s2_proto::{Job, Limits, RunResult, SpikeEvent};
use s2_sim::seqgen::{design, names, SeqGenParams};
use s2_sim::{run, FastEngine};
use std::time::{Duration, Instant};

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
    let mut job = design(&SeqGenParams { nodes: 16, steps: 1500, ..SeqGenParams::default() }).unwrap().job;
    // Every membrane recorded: one modulatory spike more or less shows in the gain neurons.
    for p in job.network.populations.iter_mut().filter(|p| p.model != s2_proto::Model::SpikeSource) {
        p.record.voltages = s2_proto::VoltageRecord::All;
    }
    let mapping = map(&job, &MapOptions::default()).unwrap();
    let emulator = spawn("127.0.0.1:0".parse().unwrap(), Faults::default()).unwrap();
    let mut board = Transceiver::open(emulator.addr()).unwrap();
    load(&mut board, &mapping).unwrap();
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
    board.inject(300, key, &[neuron]).unwrap();
    applied
        .push(Applied { step: 300, input: EngineInput::Inject { population: names::KICK.into(), neurons: vec![5] } });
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
        if let Some((tick, spikes)) = live.next_tick(Duration::from_millis(50)).unwrap() {
            for (key, neurons) in spikes {
                let &(_, population, start) = key_of.iter().find(|(k, ..)| *k == key).unwrap();
                streamed.extend(neurons.iter().map(|&n| SpikeEvent {
                    step: tick,
                    population: population as u32,
                    neuron: start + n as u32,
                }));
            }
            // While it runs (held at its grant): a kick of node 11 and the ascending drive
            // silenced, a little ahead; then the rest of the run is granted.
            if tick >= 600 && !sent_live {
                sent_live = true;
                let (key, neuron) = node(11);
                board.inject(tick + 40, key, &[neuron]).unwrap();
                applied.push(Applied {
                    step: tick + 40,
                    input: EngineInput::Inject { population: names::KICK.into(), neurons: vec![11] },
                });
                // On a tick where the drive (ISI 20 from 0) fires, so that one tick off would show.
                let silence_at = (tick + 80).div_ceil(20) * 20;
                for &(key, ..) in &ascending {
                    board.silence(silence_at, key).unwrap();
                }
                applied.push(Applied {
                    step: silence_at,
                    input: EngineInput::SetGenerators { population: names::ASCENDING_DRIVE.into(), generators: vec![] },
                });
                // A tick that has run is refused.
                match board.inject(tick, key, &[neuron]) {
                    Err(BoardError::Refused { message, .. }) => assert!(message.contains("late"), "{message}"),
                    other => panic!("a late injection: {other:?}"),
                }
                board.grant(u32::MAX).unwrap();
            }
        }
        let status = board.status().unwrap();
        if status.state != RunState::Running && live.next_tick(Duration::from_millis(20)).unwrap().is_none() {
            assert_eq!(status.state, RunState::Done, "{status:?}");
            break;
        }
        assert!(started.elapsed() < Duration::from_secs(30), "the live run did not end");
    }
    assert!(sent_live, "the run streamed its ticks");
    let result = read(&mut board, &job, &mapping, &mut |_| {}).unwrap();
    let folded = fold(&job, &applied);
    let twin = run(&mut FastEngine::new(&folded, &Limits::default()).unwrap(), &folded);
    assert_eq!(observable(&result), observable(&twin));
    // The live inputs changed the run: it differs from the job's own.
    let unsteered = run(&mut FastEngine::new(&job, &Limits::default()).unwrap(), &job);
    assert_ne!(result.batches, unsteered.batches);
    // What streamed live is what DRAM recorded.
    streamed.sort_by_key(|s| (s.step, s.population, s.neuron));
    let mut recorded: Vec<SpikeEvent> = result.spikes().copied().collect();
    recorded.sort_by_key(|s| (s.step, s.population, s.neuron));
    assert_eq!(streamed, recorded);
}
