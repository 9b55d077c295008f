//! A shared service survives its users: runaway jobs end at their limits with the service's
//! memory bounded, a job that takes the service down is not run for ever, and refusals stay
//! small and precise. The release binaries, over loopback.

use s2_e2e::{scratch, start_service, wait_for, Endpoint, Running};
use s2_proto::service::{JobState, JobStatus, Reason, Submission, Target};
use s2_proto::{codec, Job, StreamRecord};
use serde_json::json;

/// `size` lif neurons that fire at every step (bias over threshold, no refractory time), for
/// `steps` steps in batches of `batch_steps`; spikes recorded when `record`.
fn always_firing(size: u32, steps: u32, batch_steps: u32, record: bool) -> Job {
    codec::job_from_json(
        &json!({
            "format": 1,
            "name": "runaway",
            "network": {"populations": [{
                "name": "p", "size": size, "model": "lif",
                "params": {"theta": 1.0, "beta": 0.0, "bias": 2.0, "refractory": 0},
                "record": {"spikes": record},
            }]},
            "run": {"steps": steps, "batch_steps": batch_steps},
        })
        .to_string(),
    )
    .unwrap()
}

fn submit(service: &Endpoint, job: &Job) -> JobStatus {
    let submission =
        Submission { target: Target::Sim, owner: String::new(), priority: 0, job: job.clone(), live: None };
    let text = service.request("POST", "/v1/jobs").send_string(&codec::to_json(&submission)).unwrap();
    codec::from_json(&text.into_string().unwrap()).unwrap()
}

/// The spikes of a job's stored batches, counted from its spike stream as it comes.
fn stored_spikes(service: &Endpoint, id: &str) -> u64 {
    use std::io::BufRead;
    let stream = service.request("GET", &format!("/v1/jobs/{id}/spikes")).call().unwrap().into_reader();
    std::io::BufReader::new(stream)
        .lines()
        .map(|line| match codec::from_json::<StreamRecord>(&line.unwrap()).unwrap() {
            StreamRecord::Batch(batch) => batch.spikes.len() as u64,
            other => panic!("a spike stream gave {other:?}"),
        })
        .sum()
}

/// The peak resident memory of a running process, in bytes (`VmHWM`).
fn peak_rss(process: &Running) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{}/status", process.0.id())).unwrap();
    let line = status.lines().find(|l| l.starts_with("VmHWM:")).expect("VmHWM in /proc/PID/status");
    line.split_whitespace().nth(1).unwrap().parse::<u64>().unwrap() * 1024
}

/// The memory bound the service keeps under a runaway job.
const RSS_BOUND: u64 = 200 << 20;

#[test]
fn runaway_jobs_end_at_their_spike_limit_with_the_service_under_its_memory_bound() {
    let dir = scratch("hardening_runaway");
    let (process, sim) = start_service("s2-sim", &dir.join("sim"), &[]);
    // 4096 always-firing neurons for 10^7 steps: 4 × 10^10 spikes unless something stops them;
    // in small batches (the store would fill) and in one batch (memory would).
    for batch_steps in [100, 10_000_000] {
        let job = always_firing(4096, 10_000_000, batch_steps, true);
        let submitted = submit(&sim, &job);
        let ended = wait_for(&sim.client(), &submitted.id, |s| s.state.is_terminal());
        assert_eq!((ended.state, ended.reason), (JobState::Failed, Some(Reason::LimitExceeded)), "{ended:?}");
        println!("after the run: peak RSS {} MB", peak_rss(&process) >> 20);
        let message = ended.message.as_deref().unwrap_or_default();
        assert!(message.contains("max_spikes_per_job"), "{message}");
        // The batches before the limit are kept, and no more than the limit.
        let kept = stored_spikes(&sim, &submitted.id);
        assert!(kept <= 5_000_000, "{kept} spikes kept");
        if batch_steps == 100 {
            assert!(kept >= 4_000_000, "the batches before the limit are kept: {kept}");
        }
        let peak = peak_rss(&process);
        println!("batch_steps {batch_steps}: peak RSS {} MB, {kept} spikes kept", peak >> 20);
        assert!(peak < RSS_BOUND, "peak RSS {} MB over {} MB", peak >> 20, RSS_BOUND >> 20);
    }
    // The service still serves.
    let small = always_firing(4, 50, 10, true);
    let done = wait_for(&sim.client(), &submit(&sim, &small).id, |s| s.state.is_terminal());
    assert_eq!(done.state, JobState::Completed, "{done:?}");
}

#[test]
fn a_job_running_through_two_crashes_of_the_service_fails_at_the_third_start_and_the_others_run() {
    let dir = scratch("hardening_crash_loop");
    let data = dir.join("sim");
    // Long enough to be running when the service is killed; nothing recorded.
    let long = always_firing(4096, 10_000_000, 1000, false);
    let (mut process, mut sim) = start_service("s2-sim", &data, &[]);
    let id = submit(&sim, &long).id;
    for crash in 1..=2 {
        wait_for(&sim.client(), &id, |s| s.state == JobState::Running);
        process.0.kill().unwrap();
        process.0.wait().unwrap();
        (process, sim) = start_service("s2-sim", &data, &[]);
        let status = wait_for(&sim.client(), &id, |_| true);
        if crash == 1 {
            assert!(matches!(status.state, JobState::Queued | JobState::Running), "{status:?}");
            assert_eq!(status.attempts, if status.state == JobState::Running { 2 } else { 1 }, "{status:?}");
        } else {
            assert_eq!((status.state, status.reason), (JobState::Failed, Some(Reason::CrashedService)), "{status:?}");
        }
    }
    // The third start serves the others.
    let other = submit(&sim, &always_firing(4, 50, 10, true));
    assert_eq!(wait_for(&sim.client(), &other.id, |s| s.state.is_terminal()).state, JobState::Completed);
    drop(process);
}

#[test]
fn the_systemd_units_keep_what_the_services_write_private_and_sandbox_them() {
    for unit in ["s2-gateway", "s2-sim", "s2-zenoh-router"] {
        let path = s2_e2e::root().join(format!("deploy/systemd/{unit}.service"));
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        for setting in [
            "UMask=0077",
            "NoNewPrivileges=true",
            "ProtectSystem=strict",
            "ProtectHome=true",
            "PrivateTmp=true",
            "PrivateDevices=true",
            "CapabilityBoundingSet=",
        ] {
            assert!(lines.contains(&setting), "{unit}: {setting} missing");
        }
        if text.contains("StateDirectory=") {
            assert!(lines.contains(&"StateDirectoryMode=0700"), "{unit}: StateDirectoryMode=0700 missing");
        }
    }
}

#[test]
fn half_open_connections_are_closed_at_the_header_timeout_and_past_the_cap_at_once() {
    use std::io::Read;
    let dir = scratch("hardening_half_open");
    let config = dir.join("sim.toml");
    std::fs::write(&config, "http_header_timeout_ms = 500\nhttp_max_connections = 100\n").unwrap();
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &["--config", config.to_str().unwrap()]);
    let address = sim.url.trim_start_matches("http://").to_string();
    // 150 connections that never send a byte: 100 are held until the header timeout, the rest
    // closed at once (which ones depends on the order the kernel hands them over).
    let closing: Vec<_> = (0..150)
        .map(|_| {
            let address = address.clone();
            std::thread::spawn(move || {
                let mut stream = std::net::TcpStream::connect(&address).unwrap();
                let connected = std::time::Instant::now();
                stream.set_read_timeout(Some(std::time::Duration::from_secs(10))).unwrap();
                let mut byte = [0u8; 1];
                // EOF or a reset: the server closed it; a timeout or a byte is a failure.
                let closed = match stream.read(&mut byte) {
                    Ok(n) => n == 0,
                    Err(e) => !matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut),
                };
                closed.then(|| connected.elapsed())
            })
        })
        .collect();
    let after: Vec<std::time::Duration> =
        closing.into_iter().map(|t| t.join().unwrap().expect("a silent connection stayed open")).collect();
    let at_once = after.iter().filter(|t| t.as_millis() < 400).count();
    let at_timeout = after.iter().filter(|t| t.as_millis() >= 450).count();
    assert!(at_once >= 40 && at_timeout >= 90 && at_once + at_timeout == 150, "closed at {after:?}");
    // With the silent ones gone the service answers.
    let answer = ureq::get(&format!("{}/healthz", sim.url)).call().unwrap().into_string().unwrap();
    assert_eq!(answer, "ok\n");
}
