//! Board path figures over loopback: per-phase times (map, load, run, read) and transceiver
//! throughput for the paper's N = 512 sequence generator, with the fast CPU engine's time for the
//! same job as the baseline measured in the same run.
//!
//! `cargo bench -p s2-board --bench board`

use s2_board::cache::ImageCache;
use s2_board::chip::PES_USER;
use s2_board::host::run_job;
use s2_board::mapper::{MapOptions, StimulusMode};
use s2_board::server::{spawn, Faults};
use s2_board::transceiver::Transceiver;
use s2_engine::seqgen::{design, SeqGenParams};
use s2_engine::{run, FastEngine};
use s2_proto::{validate, Limits, ValidJob};
use std::time::Instant;

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// Raw transceiver throughput on loopback: SRAM writes over every PE and DRAM reads, against
/// 1 Gbit Ethernet's payload rate (about 117 MB/s), the board's real link.
fn transfers() {
    const ETHERNET_MB_S: f64 = 117.0;
    let board = spawn("127.0.0.1:0".parse().unwrap(), Faults::default()).unwrap();
    let mut transceiver = Transceiver::open(board.addr()).unwrap();
    let image = vec![0xA5u8; 64 * 1024];
    let writes: Vec<(u16, u32, &[u8])> = (0..PES_USER as u16).map(|pe| (pe, 0, image.as_slice())).collect();
    let bytes = (image.len() * PES_USER) as f64;
    let (mut write, mut read) = (Vec::new(), Vec::new());
    for _ in 0..5 {
        let started = Instant::now();
        transceiver.write_srams(&writes).unwrap();
        write.push(bytes / started.elapsed().as_secs_f64() / 1e6);
        let started = Instant::now();
        transceiver.read_drams(&[(0, bytes as u64)]).unwrap();
        read.push(bytes / started.elapsed().as_secs_f64() / 1e6);
    }
    let (write, read) = (median(write), median(read));
    let stats = &transceiver.stats;
    println!("  {} requests, {} retransmitted", stats.requests, stats.retransmissions);
    println!(
        "transceiver over loopback, {:.1} MB each way (median of 5): SRAM write {write:.1} MB/s ({:.2}x 1 GbE), \
         DRAM read {read:.1} MB/s ({:.2}x 1 GbE)",
        bytes / 1e6,
        write / ETHERNET_MB_S,
        read / ETHERNET_MB_S
    );
}

/// The image cache: map + load of a job whose network the board ran just before (other
/// stimulus; other run length), against the first job's.
fn cache() {
    let trials = 7;
    let board = spawn("127.0.0.1:0".parse().unwrap(), Faults::default()).unwrap();
    let job_of = |steps: u32, delay: u32| {
        let mut job = design(&SeqGenParams::sized(512, steps)).unwrap().job;
        for generator in job.stimulus.iter_mut().flat_map(|s| &mut s.generators) {
            if let s2_proto::Generator::Periodic(p) = generator {
                p.start += delay;
            }
        }
        validate(&job, &Limits::default()).unwrap()
    };
    let (first_job, other_stimulus, other_length) = (job_of(150, 0), job_of(150, 5), job_of(300, 0));
    let map_and_load = |cache: &mut ImageCache, job: &ValidJob| {
        let mut transceiver = Transceiver::open(board.addr()).unwrap();
        let (_, run) = run_job(&mut transceiver, cache, job, &MapOptions::default(), None, &mut |_| {}).unwrap();
        ((run.times.map + run.times.load).as_secs_f64() * 1e3, run.loaded.bytes_written)
    };
    let mut times = [Vec::new(), Vec::new(), Vec::new()];
    let mut written = [0; 3];
    for _ in 0..trials {
        for (k, second) in [&other_stimulus, &other_length].into_iter().enumerate() {
            let mut cache = ImageCache::default();
            // A fresh cache: the first job maps and loads everything.
            for (slot, job) in [(0, &first_job), (k + 1, second)] {
                let (ms, bytes) = map_and_load(&mut cache, job);
                times[slot].push(ms);
                written[slot] = bytes;
            }
        }
    }
    let [first, stimulus, length] = times.map(median);
    println!("image cache, N = 512 sequence generator (median of {trials}): map + load");
    println!("  first job                  {first:>7.2} ms  {:>7} bytes written", written[0]);
    for (name, ms, bytes) in
        [("other stimulus, same length", stimulus, written[1]), ("other run length", length, written[2])]
    {
        println!("  {name:<27}{ms:>7.2} ms  {bytes:>7} bytes written  ({:.1} % of the first)", 100.0 * ms / first);
    }
}

fn main() {
    transfers();
    cache();
    let trials = 7;
    println!("board path over loopback, N = 512 sequence generator, 150 steps (median of {trials})");
    println!(
        "{:<11} {:>6} {:>10} {:>9} {:>9} {:>9} {:>9} {:>10} {:>10}",
        "stimulus", "PEs", "bytes", "map ms", "load ms", "run ms", "read ms", "load MB/s", "cpu ms"
    );
    for (name, stimulus) in [("procedural", StimulusMode::Procedural), ("stored", StimulusMode::Stored)] {
        let job = validate(&design(&SeqGenParams::sized(512, 150)).unwrap().job, &Limits::default()).unwrap();
        let board = spawn("127.0.0.1:0".parse().unwrap(), Faults::default()).unwrap();
        let mut phases = [Vec::new(), Vec::new(), Vec::new(), Vec::new()];
        let (mut throughput, mut cpu) = (Vec::new(), Vec::new());
        let (mut pes, mut bytes) = (0, 0);
        for _ in 0..trials {
            let mut transceiver = Transceiver::open(board.addr()).unwrap();
            let options = MapOptions { stimulus, ..MapOptions::default() };
            let (_, report) =
                run_job(&mut transceiver, &mut ImageCache::default(), &job, &options, None, &mut |_| {}).unwrap();
            let t = report.times;
            for (k, d) in [t.map, t.load, t.run, t.read].into_iter().enumerate() {
                phases[k].push(d.as_secs_f64() * 1e3);
            }
            // Loading writes every byte once; the read-back check is a CRC per region.
            throughput.push(report.loaded.bytes_written as f64 / t.load.as_secs_f64() / 1e6);
            (pes, bytes) = (report.pes, report.loaded.bytes_written);
            let started = Instant::now();
            run(&mut FastEngine::new(&job), &job);
            cpu.push(started.elapsed().as_secs_f64() * 1e3);
        }
        let [map, load, run_ms, read] = phases.map(median);
        println!(
            "{name:<11} {pes:>6} {bytes:>10} {map:>9.2} {load:>9.2} {run_ms:>9.2} {read:>9.2} {:>10.1} {:>10.3}",
            median(throughput),
            median(cpu)
        );
    }
}
