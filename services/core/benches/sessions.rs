//! Many short runs on the emulated board, in a session against as separate jobs: 50 runs of a
//! 10-population network, each with a new stimulus, one after another, on a quiet board and
//! with another user keeping jobs of another network queued; the time per run (from submission
//! to its completed status, and of that what lies outside the chip run), the image bytes each run
//! writes to the board, and how long the other user's jobs wait while the session is held.
//!
//! `cargo bench -p s2-core --bench sessions`

use s2_core::auth::Identity;
use s2_core::runner::{BoardRunner, Runner};
use s2_core::scheduler::FairShare;
use s2_core::service::{Service, Settings};
use s2_core::store::Store;
use s2_proto::service::{JobState, JobStatus, SessionRequest, SessionState, Submission, Target};
use s2_proto::{codec, Job};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const RUNS: usize = 50;
const POPULATIONS: usize = 10;

/// A chain of ten 16-neuron LIF populations driven by a source whose spikes depend on `sample`.
fn network(sample: usize) -> Job {
    chain(POPULATIONS, 16, sample)
}

/// A chain of `populations` LIF populations of `size` neurons driven by a source whose spikes
/// depend on `sample`.
fn chain(populations_n: usize, size: usize, sample: usize) -> Job {
    let mut populations = vec![serde_json::json!({"name": "stim", "size": size, "model": "spike_source"})];
    let mut projections = Vec::new();
    for k in 0..populations_n {
        populations.push(serde_json::json!({
            "name": format!("p{k}"), "size": size, "model": "lif",
            "params": {"theta": 1.0, "beta": 0.9, "alpha_exc": 0.5}, "record": {"spikes": true}
        }));
        let pre = if k == 0 { "stim".to_string() } else { format!("p{}", k - 1) };
        projections.push(serde_json::json!({
            "pre": pre, "post": format!("p{k}"), "receptor": "exc", "connector": {"one_to_one": {"weight": 3}}
        }));
    }
    let times: Vec<serde_json::Value> =
        (0..size).map(|n| serde_json::json!({"neuron": n, "steps": [(n * 7 + sample * 3) % 90]})).collect();
    let job = serde_json::json!({
        "format": 1, "name": "chain",
        "network": {"populations": populations, "projections": projections},
        "stimulus": [{"population": "stim", "generators": [{"times": times}]}],
        "run": {"steps": 100, "batch_steps": 100}
    });
    codec::job_from_json(&job.to_string()).unwrap()
}

fn ended(service: &Service, who: &Identity, id: &str) -> JobStatus {
    loop {
        let status = service.status(who, id).unwrap();
        if status.state.is_terminal() {
            assert_eq!(status.state, JobState::Completed, "{status:?}");
            return status;
        }
        std::thread::sleep(Duration::from_micros(200));
    }
}

/// Milliseconds of the run's `running` phase, from its transitions.
fn chip_ms(status: &JobStatus) -> u64 {
    let at = |state| status.history.iter().rev().find(|t| t.state == state).map(|t| t.at_ms);
    at(JobState::Reading).zip(at(JobState::Running)).map_or(0, |(end, start)| end - start)
}

/// Time per run (median, ms), of which outside the chip run (median, ms), and image bytes
/// written per run (after the first: median) of `RUNS` runs submitted by `submit`.
fn runs(service: &Service, board: &BoardRunner, submit: impl Fn(Job) -> String) -> (f64, f64, u64, u64) {
    let ada = Identity::user("ada");
    let (mut per_run, mut outside, mut written) = (Vec::new(), Vec::new(), Vec::new());
    for sample in 0..RUNS {
        let before = board.bytes_written();
        let started = Instant::now();
        let id = submit(network(sample));
        let status = ended(service, &ada, &id);
        let took = started.elapsed().as_secs_f64() * 1e3;
        per_run.push(took);
        outside.push(took - chip_ms(&status) as f64);
        written.push(board.bytes_written() - before);
    }
    let median = |mut values: Vec<f64>| {
        values.sort_by(f64::total_cmp);
        values[values.len() / 2]
    };
    let first = written[0];
    let mut rest = written[1..].to_vec();
    rest.sort_unstable();
    (median(per_run), median(outside), first, rest[rest.len() / 2])
}

/// Keeps `queued` jobs of `who` (of another network than Ada's) in the queue until `stop`;
/// the waits of those that started, in seconds.
fn keep_queued(service: &Service, who: &Identity, queued: usize, stop: &AtomicBool) -> Vec<f64> {
    let mut pending: Vec<(String, Instant)> = Vec::new();
    let mut waits = Vec::new();
    while !stop.load(Ordering::SeqCst) {
        pending.retain(|(id, submitted)| {
            let status = service.status(who, id).unwrap();
            if status.state == JobState::Queued {
                return true;
            }
            waits.push(submitted.elapsed().as_secs_f64());
            false
        });
        while pending.len() < queued {
            let id = service.submit(who, &Submission::new(Target::Board, chain(20, 8, pending.len()))).unwrap().id;
            pending.push((id, Instant::now()));
        }
        // Looked at as a user's client would: not so often that the looking is the load.
        std::thread::sleep(Duration::from_millis(20));
    }
    for (id, _) in pending {
        let _ = service.cancel(who, &id);
    }
    waits
}

fn main() {
    let emulator = s2_board::server::spawn("127.0.0.1:0".parse().unwrap(), Default::default()).unwrap();
    let board = Arc::new(BoardRunner::new(emulator.addr(), s2_board::mapper::MapOptions::default(), None));
    let runners: Vec<(Arc<dyn Runner>, Vec<Target>)> = vec![(board.clone(), vec![Target::Board])];
    let settings = Settings { scheduler: Box::new(FairShare::default()), ..Settings::default() };
    let service = Service::with("bench", Store::open(std::path::Path::new(":memory:")).unwrap(), runners, settings);
    service.start().unwrap();
    let (ada, bob) = (Identity::user("ada"), Identity::user("bob"));
    println!("{RUNS} runs of a {POPULATIONS}-population network (16 neurons each, 100 steps), a new stimulus each, emulated board:");
    for busy in [false, true] {
        println!(
            "{}",
            if busy {
                "with bob keeping 4 jobs of a 20-population network queued (fair share):"
            } else {
                "on a quiet board:"
            }
        );
        let stop = AtomicBool::new(false);
        let (alone, held, status, bob_waits) = std::thread::scope(|scope| {
            let bob_waits = busy.then(|| scope.spawn(|| keep_queued(&service, &bob, 4, &stop)));
            let alone =
                runs(&service, &board, |job| service.submit(&ada, &Submission::new(Target::Board, job)).unwrap().id);
            let request = SessionRequest { target: Target::Board, ..SessionRequest::default() };
            let session = service.open_session(&ada, &request).unwrap().id;
            while service.session_status(&ada, &session).unwrap().state != SessionState::Open {
                std::thread::sleep(Duration::from_millis(1));
            }
            let held = runs(&service, &board, |job| {
                let submission = Submission { session: Some(session.clone()), ..Submission::new(Target::Board, job) };
                service.submit(&ada, &submission).unwrap().id
            });
            service.close_session(&ada, &session).unwrap();
            while service.session_status(&ada, &session).unwrap().state != SessionState::Closed {
                std::thread::sleep(Duration::from_millis(1));
            }
            // Bob's jobs run on a while after the session, then he stops.
            std::thread::sleep(Duration::from_millis(200));
            stop.store(true, Ordering::SeqCst);
            let status = service.session_status(&ada, &session).unwrap();
            (alone, held, status, bob_waits.map(|waits| waits.join().unwrap()))
        });
        for (name, (per_run, outside, first, rest)) in [("separate jobs", alone), ("in a session", held)] {
            println!(
                "  {name:<14} {per_run:>6.2} ms per run (median), {outside:>6.2} ms of it outside the chip run; image bytes written: {first} the first run, {rest} per run after (median)"
            );
        }
        println!("  a session's runs take {:.2}x the time of separate jobs", held.0 / alone.0);
        println!(
            "  the session held the board {:.2} s, its runs {:.2} s",
            status.held_ms as f64 / 1e3,
            status.run_ms as f64 / 1e3
        );
        if let Some(mut waits) = bob_waits {
            waits.sort_by(f64::total_cmp);
            println!(
                "  bob's {} jobs that started waited {:.3} s at the median, {:.3} s at the longest (the session's hold)",
                waits.len(),
                waits[waits.len() / 2],
                waits[waits.len() - 1]
            );
        }
    }
    service.stop();
}
