//! Live-job figures over zenoh on loopback, the simulation service in-process:
//! - round trip at 1 ms pacing, on the CPU twin and on the emulated board: the robot publishes
//!   an injection for the next step and waits for the first spike batch that depends on it (a
//!   relay neuron that fires one step after the injected spike), median and p99, with the late
//!   ticks of the run;
//! - the baseline, beside each paced run: a bare loop sleeping to 1 ms deadlines at real-time
//!   priority (where allowed), whose late ticks are the machine's stalls, not the service's; the
//!   round trips are also reported without the trials a stall overlapped;
//! - free-running throughput (ticks/s) of the N = 64 and N = 512 sequence generator with a spike
//!   batch and a polar state published every tick and read by the robot.
//!
//! `cargo bench -p s2-core --bench live` (S2_BENCH_LIVE_S sets the paced run's length, default 60 s).

use s2_client::ZenohClient;
use s2_core::program::start_in_process;
use s2_core::runner::{BoardRunner, Runner, SimRunner};
use s2_engine::seqgen::{design, SeqGenParams};
use s2_proto::live::{Inject, Live, LiveInput};
use s2_proto::service::{Submission, Target};
use s2_proto::{codec, Job};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// `examples/relay.json` for `steps`, a batch per step: a spike source `input` and a `relay`
/// neuron that fires the step after each input spike.
fn relay_job(steps: u32) -> Job {
    let mut job = codec::job_from_json(include_str!("../../../examples/relay.json")).expect("the relay job");
    job.run.steps = steps;
    job.run.batch_steps = 1;
    job
}

/// The machine's own stalls, the baseline of the live runs': on each CPU a thread that sleeps
/// to 1 ms deadlines beside them — at real-time priority where the system allows, so that this
/// process's own threads cannot hold it up, only the machine (a virtual machine's host may
/// stop one virtual CPU and not the other) — and notes each stretch in which it woke over a
/// tick late.
struct StallMonitor {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<Stalls>>,
}

#[derive(Default)]
struct Stalls {
    /// Ticks the monitor woke over a tick late, as a live run counts its late ticks.
    late: u32,
    ticks: u32,
    /// Each stall: from the deadline missed to the late wake-up.
    spans: Vec<(Instant, Instant)>,
    realtime: bool,
}

impl Stalls {
    fn during(&self, from: Instant, to: Instant) -> bool {
        self.spans.iter().any(|&(a, b)| a < to && b > from)
    }
}

/// The calling thread on CPU `cpu` only, at real-time (FIFO) priority; false where the system
/// refuses either.
fn pin_realtime(cpu: usize) -> bool {
    let param = libc::sched_param { sched_priority: 10 };
    // SAFETY: `set` and `param` are valid for the calls, and pid 0 is the calling thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
            && libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0
    }
}

impl StallMonitor {
    fn start() -> StallMonitor {
        let stop = Arc::new(AtomicBool::new(false));
        let cpus = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
        let threads = (0..cpus).map(|cpu| Self::watch(cpu, stop.clone())).collect();
        StallMonitor { stop, threads }
    }

    fn watch(cpu: usize, stopping: Arc<AtomicBool>) -> std::thread::JoinHandle<Stalls> {
        std::thread::spawn(move || {
            let mut stalls = Stalls { realtime: pin_realtime(cpu), ..Stalls::default() };
            let tick = Duration::from_millis(1);
            let start = Instant::now();
            while !stopping.load(Ordering::Relaxed) {
                let due = start + tick * stalls.ticks;
                let now = Instant::now();
                if now < due {
                    std::thread::sleep(due - now);
                } else if now - due > tick {
                    stalls.late += 1;
                    match stalls.spans.last_mut() {
                        Some(span) if span.1 >= due => span.1 = now,
                        _ => stalls.spans.push((due, now)),
                    }
                }
                stalls.ticks += 1;
            }
            stalls
        })
    }

    /// Every CPU's stalls: late ticks summed, spans of all.
    fn finish(self) -> Stalls {
        self.stop.store(true, Ordering::Relaxed);
        let each: Vec<Stalls> = self.threads.into_iter().map(|t| t.join().unwrap()).collect();
        Stalls {
            late: each.iter().map(|s| s.late).sum(),
            ticks: each.iter().map(|s| s.ticks).sum(),
            realtime: each.iter().all(|s| s.realtime),
            spans: each.into_iter().flat_map(|s| s.spans).collect(),
        }
    }
}

fn percentile(mut values: Vec<f64>, p: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    values[((values.len() - 1) as f64 * p).round() as usize]
}

/// Paced live run of the relay job on `target` for `seconds`: round trips and late ticks, beside
/// the machine's own stalls.
fn paced_round_trips(client: &ZenohClient, target: Target, seconds: u64) {
    let live = Live { tick_us: Some(1000), lease_ms: 2000, seqgen: None };
    let ticks = seconds as u32 * 1000;
    let submission = Submission { live: Some(live), ..Submission::new(target, relay_job(ticks)) };
    let mut job = client.start_live(&submission).unwrap();
    // The job has started when its first batch arrives.
    job.next_batch(Duration::from_secs(10)).unwrap().expect("the live job starts");
    let monitor = StallMonitor::start();
    let started = Instant::now();
    let mut trials: Vec<(Instant, Instant)> = Vec::new();
    'trials: while started.elapsed() < Duration::from_secs(seconds.saturating_sub(1).max(1)) {
        // Let the previous trial's batches go by, then send and time.
        while job.next_batch(Duration::from_millis(0)).unwrap().is_some() {}
        let sent = Instant::now();
        job.send(None, LiveInput::Inject(Inject { population: "input".into(), neurons: vec![0] })).unwrap();
        loop {
            match job.next_batch(Duration::from_millis(500)).unwrap() {
                Some(batch) if !batch.spikes.is_empty() => {
                    trials.push((sent, Instant::now()));
                    break;
                }
                Some(_) => {}
                None => break 'trials,
            }
        }
        std::thread::sleep(Duration::from_millis(7));
    }
    let counters = job.status().unwrap().live.clone().unwrap_or_default();
    let stalls = monitor.finish();
    let ms = |(sent, got): &(Instant, Instant)| (*got - *sent).as_secs_f64() * 1e3;
    let all: Vec<f64> = trials.iter().map(ms).collect();
    let clear: Vec<f64> = trials.iter().filter(|(a, b)| !stalls.during(*a, *b)).map(ms).collect();
    println!(
        "{}: round trip at 1 ms pacing (input published → first batch that depends on it), {} trials over {:.0} s: median {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        target.name(),
        all.len(),
        started.elapsed().as_secs_f64(),
        percentile(all.clone(), 0.5),
        percentile(all.clone(), 0.99),
        percentile(all.clone(), 1.0)
    );
    println!(
        "  the {} trials the machine did not stall during: median {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        clear.len(),
        percentile(clear.clone(), 0.5),
        percentile(clear.clone(), 0.99),
        percentile(clear, 1.0)
    );
    println!(
        "  the paced run: {} ticks, {} late ticks, {} inputs applied, {} dropped, {} outputs dropped",
        counters.step, counters.late_ticks, counters.inputs_applied, counters.inputs_dropped, counters.outputs_dropped
    );
    println!(
        "  the machine meanwhile (a bare 1 ms sleep loop on each CPU{}): {} of {} ticks over a tick late, in {} stalls, worst {:.1} ms",
        if stalls.realtime { ", pinned, at real-time priority" } else { ", normal priority" },
        stalls.late,
        stalls.ticks,
        stalls.spans.len(),
        stalls.spans.iter().map(|(a, b)| (*b - *a).as_secs_f64() * 1e3).fold(0.0, f64::max)
    );
}

fn main() {
    let data = std::env::temp_dir().join(format!("s2-bench-live-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&data);
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let emulator = s2_board::server::spawn("127.0.0.1:0".parse().unwrap(), Default::default()).unwrap();
    let board = BoardRunner::new(emulator.addr(), s2_board::mapper::MapOptions::default(), None);
    let runners: Vec<(Arc<dyn Runner>, Vec<Target>)> =
        vec![(Arc::new(SimRunner), vec![Target::Sim]), (Arc::new(board), vec![Target::Board])];
    let (service, endpoint, token) =
        start_in_process(&runtime, ("bench", &data, "live.sqlite"), runners, "s2/bench").unwrap();
    let client = ZenohClient::connect(std::slice::from_ref(&endpoint), "s2/bench", &token).unwrap();

    let seconds: u64 = std::env::var("S2_BENCH_LIVE_S").ok().and_then(|s| s.parse().ok()).unwrap_or(60);
    for (target, share) in [(Target::Sim, 1.0), (Target::Board, 0.5)] {
        paced_round_trips(&client, target, (seconds as f64 * share).max(2.0) as u64);
    }

    for nodes in [64, 512] {
        let steps = 20_000;
        let mut params = SeqGenParams::sized(nodes, steps);
        params.control.speed_isi = 20.0.into();
        let mut seqgen = design(&params).unwrap().job;
        seqgen.run.batch_steps = 1;
        let live = Live { tick_us: None, lease_ms: 5000, seqgen: Some(params.design.clone()) };
        let submission = Submission { live: Some(live), ..Submission::new(Target::Sim, seqgen) };
        let job = client.start_live(&submission).unwrap();
        let (mut batches, mut polar, mut first) = (0u64, 0u64, None);
        let mut last_step = 0;
        while last_step < steps {
            if let Some(batch) = job.next_batch(Duration::from_secs(10)).unwrap() {
                first.get_or_insert_with(Instant::now);
                batches += 1;
                last_step = batch.step_end;
            } else {
                break;
            }
            while job.next_polar(Duration::from_millis(0)).unwrap().is_some() {
                polar += 1;
            }
        }
        let elapsed = first.map_or(Duration::ZERO, |f| f.elapsed()).as_secs_f64();
        println!(
            "free-running N = {nodes} sequence generator, live output every tick: {:.0} ticks/s ({batches} batches and {polar} polar states received, {:.1} µs per tick)",
            last_step as f64 / elapsed,
            elapsed * 1e6 / last_step as f64
        );
    }
    service.stop();
    let _ = std::fs::remove_dir_all(&data);
}
