//! The PE program's predicted chip time, from instruction counts on an emulated Cortex-M4F: the
//! paper's sequence generator at N = 4 … 512 (150 steps) runs on the emulated board with its PEs
//! traced, every PE is replayed on QEMU's mps2-an386 (checked bit for bit against the native
//! run), and the slowest PE's instructions per tick become microseconds at a stated clock and
//! cycles per instruction. Beside it, the emulator's own time per tick (native, untraced).
//!
//! `cargo bench -p s2-board --bench firmware` (needs gcc-arm-none-eabi, libnewlib-arm-none-eabi,
//! qemu-system-arm, make); `-- 512 1024` runs only those sizes and shows what the slowest PE of a
//! tick spends.

use s2_board::budget::PeClock;
use s2_board::cache::ImageCache;
use s2_board::firmware::{Event, PeTrace};
use s2_board::host::run_job;
use s2_board::image;
use s2_board::m4::{Firmware, M4Run, Timing};
use s2_board::mapper::MapOptions;
use s2_board::server::{spawn, Faults};
use s2_board::transceiver::Transceiver;
use s2_engine::seqgen::{design, SeqGenParams};
use s2_proto::{validate, Limits};
use std::collections::BTreeMap;
use std::time::Duration;

const STEPS: u32 = 150;

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// Least squares `y = a + b·x`.
fn fit(points: &[(f64, f64)]) -> (f64, f64) {
    let n = points.len() as f64;
    let (sx, sy) = points.iter().fold((0.0, 0.0), |(sx, sy), (x, y)| (sx + x, sy + y));
    let (mx, my) = (sx / n, sy / n);
    let sxx: f64 = points.iter().map(|(x, _)| (x - mx) * (x - mx)).sum();
    let sxy: f64 = points.iter().map(|(x, y)| (x - mx) * (y - my)).sum();
    let b = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    (my - b * mx, b)
}

/// Run the N-node sequence generator on a traced emulated board and replay it on the Cortex-M4F;
/// also the board's own prediction of its mean time per tick (`budget`), in µs.
fn replayed(firmware: &Firmware, nodes: u32) -> (Vec<PeTrace>, M4Run, f64) {
    let job = validate(&design(&SeqGenParams::sized(nodes, STEPS)).unwrap().job, &Limits::default()).unwrap();
    let board = spawn("127.0.0.1:0".parse().unwrap(), Faults::default()).unwrap();
    board.record_traces();
    let mut transceiver = Transceiver::open(board.addr()).unwrap();
    let (_, ran) =
        run_job(&mut transceiver, &mut ImageCache::default(), &job, &MapOptions::default(), None, &mut |_| {}).unwrap();
    let traces = board.take_traces();
    let replay = firmware.run(&traces, Duration::from_secs(600)).unwrap();
    assert_eq!(replay.first_difference(&traces), None, "N = {nodes}: the Arm build differs");
    (traces, replay, ran.chip.mean_us)
}

/// What the slowest PE of each tick spent, on average over the ticks: its own tick (neurons or
/// sources), and the packets it received in that tick's period.
fn slowest_pes(traces: &[PeTrace], replay: &M4Run) {
    // Per PE, per tick period: (own instructions, packets, their instructions).
    let periods: Vec<Vec<(u64, u64, u64)>> = traces
        .iter()
        .zip(&replay.pes)
        .map(|(trace, pe)| {
            let mut periods: Vec<(u64, u64, u64)> = Vec::new();
            let mut ahead = 0;
            for (event, &cost) in trace.events.iter().zip(&pe.instructions) {
                match event {
                    Event::Tick => periods.push((std::mem::take(&mut ahead) + cost, 0, 0)),
                    Event::Packet(_) => {
                        if let Some(last) = periods.last_mut() {
                            (last.1, last.2) = (last.1 + 1, last.2 + cost);
                        }
                    }
                    _ => ahead += cost,
                }
            }
            periods
        })
        .collect();
    let ticks = periods.iter().map(Vec::len).max().unwrap_or(0);
    // Each PE by its neurons and their model, the kind the summary groups by.
    let kind_of: Vec<String> = traces
        .iter()
        .map(|trace| {
            let image = image::decode(bytemuck::cast_slice(&trace.sram)).unwrap();
            format!("{} {}", image.neurons, image.body.model().name())
        })
        .collect();
    let mut kinds: BTreeMap<&str, (u64, u64, u64, u64)> = BTreeMap::new();
    for t in 1..ticks {
        let Some((k, &(own, packets, cost))) = periods
            .iter()
            .enumerate()
            .filter_map(|(k, p)| p.get(t).map(|period| (k, period)))
            .max_by_key(|(_, &(own, _, cost))| own + cost)
        else {
            continue;
        };
        let entry = kinds.entry(&kind_of[k]).or_default();
        *entry = (entry.0 + 1, entry.1 + own, entry.2 + packets, entry.3 + cost);
    }
    for (kind, (count, own, packets, cost)) in kinds {
        println!(
            "   slowest in {count} of ticks 1..{ticks}: a PE of {kind} neurons, {:.0} instructions of its own, {:.1} packets of {:.0}",
            own as f64 / count as f64,
            packets as f64 / count as f64,
            cost as f64 / packets.max(1) as f64
        );
    }
}

fn main() {
    let dir = std::env::temp_dir().join(format!("s2gate-firmware-bench-{}", std::process::id()));
    let firmware = Firmware::build(&dir).unwrap_or_else(|e| panic!("{e}"));
    let size = firmware.size().unwrap();
    let (slow, fast) = (PeClock::default(), PeClock { mhz: 300.0, ..PeClock::default() });
    println!(
        "PE program (Cortex-M4F, -O2): {} bytes of code, {} data, {} bss, at most {} bytes of stack",
        size.code, size.data, size.bss, size.stack
    );
    println!(
        "sequence generator, {STEPS} steps; chip time = the slowest PE's instructions per tick × {} cycles per instruction at {} MHz (and at {} MHz)",
        slow.cycles_per_instruction, slow.mhz, fast.mhz
    );
    println!(
        "{:>5} {:>5} {:>13} {:>12} {:>13} {:>13} {:>13} {:>13} {:>13}",
        "N", "PEs", "instr/tick", "most", "µs @150 MHz", "most µs", "µs @300 MHz", "predicted µs", "emulator µs"
    );
    let mut per_model: BTreeMap<&str, Vec<(f64, f64)>> = BTreeMap::new();
    let (mut packets, mut packet_instructions) = (0u64, 0u64);
    let mut within_1ms = 0;
    let mut too_slow = None;
    let chosen: Vec<u32> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let sizes =
        if chosen.is_empty() { vec![4u32, 8, 16, 32, 64, 128, 256, 512, 1024, 2048, 4096] } else { chosen.clone() };
    for nodes in sizes {
        let job = validate(&design(&SeqGenParams::sized(nodes, STEPS)).unwrap().job, &Limits::default()).unwrap();
        let board = spawn("127.0.0.1:0".parse().unwrap(), Faults::default()).unwrap();
        // The emulator's own speed, untraced (median of 5 runs).
        let emulator_us = median(
            (0..5)
                .map(|_| {
                    let mut transceiver = Transceiver::open(board.addr()).unwrap();
                    let (_, run) = run_job(
                        &mut transceiver,
                        &mut ImageCache::default(),
                        &job,
                        &MapOptions::default(),
                        None,
                        &mut |_| {},
                    )
                    .unwrap();
                    run.times.run.as_secs_f64() * 1e6 / STEPS as f64
                })
                .collect(),
        );
        let (traces, replay, predicted_us) = replayed(&firmware, nodes);
        let timing = Timing::of(&traces, &replay);
        let (mean, most) = (timing.mean_slowest(), timing.max_slowest() as f64);
        println!(
            "{nodes:>5} {:>5} {mean:>13.0} {most:>12.0} {:>13.1} {:>13.1} {:>13.1} {predicted_us:>13.1} {emulator_us:>13.1}",
            traces.len(),
            slow.seconds(mean) * 1e6,
            slow.seconds(most) * 1e6,
            fast.seconds(mean) * 1e6,
        );
        if slow.seconds(most) <= 1e-3 && too_slow.is_none() {
            within_1ms = nodes;
        } else if too_slow.is_none() {
            too_slow = Some(nodes);
        }
        for (trace, pe) in traces.iter().zip(&replay.pes) {
            let image = image::decode(bytemuck::cast_slice(&trace.sram)).unwrap();
            let ticks: Vec<u64> = trace
                .events
                .iter()
                .zip(&pe.instructions)
                .filter(|(e, _)| **e == Event::Tick)
                .map(|(_, &c)| c)
                .collect();
            let mean_tick = ticks.iter().sum::<u64>() as f64 / ticks.len() as f64;
            per_model.entry(image.body.model().name()).or_default().push((image.neurons as f64, mean_tick));
        }
        packets += timing.packets;
        packet_instructions += timing.packet_instructions;
        if !chosen.is_empty() {
            slowest_pes(&traces, &replay);
        }
    }
    for (model, points) in &per_model {
        let (fixed, per_neuron) = fit(points);
        println!("a {model} PE's tick: {fixed:.0} + {per_neuron:.1} instructions per neuron ({} PEs)", points.len());
    }
    println!(
        "a received spike: {:.0} instructions on average ({packets} spikes; the population-table search and the synapses it reaches)",
        packet_instructions as f64 / packets.max(1) as f64
    );
    // Bisect between the last size whose busiest tick fits 1 ms and the first that does not.
    if let Some(mut bad) = too_slow {
        while bad - within_1ms > 1 {
            let mid = within_1ms + (bad - within_1ms) / 2;
            let (traces, replay, _) = replayed(&firmware, mid);
            match slow.seconds(Timing::of(&traces, &replay).max_slowest() as f64) <= 1e-3 {
                true => within_1ms = mid,
                false => bad = mid,
            }
        }
    }
    println!(
        "a 1 ms tick at {} MHz holds {:.0} instructions; the largest N whose busiest tick fits: {within_1ms}",
        slow.mhz,
        slow.instructions_in(1e-3)
    );
    let _ = std::fs::remove_dir_all(&dir);
}
