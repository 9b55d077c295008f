//! A shared service survives its users: runaway jobs end at their limits with the service's
//! memory bounded, a job that takes the service down is not run for ever, and refusals stay
//! small and precise. The release binaries, over loopback.

mod access;
mod hostile_input;

use s2_e2e::{scratch, start_service, wait_for, Endpoint, Running};
use s2_engine::testgen::always_firing;
use s2_proto::service::{JobState, JobStatus, Reason, Submission, Target};
use s2_proto::{codec, Job, StreamRecord};
use serde_json::json;

fn submit(service: &Endpoint, job: &Job) -> JobStatus {
    let submission = Submission::new(Target::Sim, job.clone());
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

/// (status, body) of a request, whatever its status.
fn answer(request: ureq::Request, body: Option<&[u8]>) -> (u16, String) {
    let outcome = match body {
        Some(body) => request.set("content-type", "application/json").send_bytes(body),
        None => request.call(),
    };
    match outcome {
        Ok(response) | Err(ureq::Error::Status(_, response)) => {
            let status = response.status();
            let mut text = String::new();
            std::io::Read::read_to_string(&mut response.into_reader(), &mut text).unwrap();
            (status, text)
        }
        Err(e) => panic!("{e}"),
    }
}

fn service_text(service: &Endpoint, path: &str, accept: &str) -> String {
    answer(service.request("GET", path).set("accept", accept), None).1
}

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
fn half_open_connections_are_closed_at_the_header_timeout_or_past_the_cap_for_newcomers() {
    use std::io::Read;
    let dir = scratch("hardening_half_open");
    let config = dir.join("sim.toml");
    std::fs::write(
        &config,
        "http_header_timeout_ms = 2000\nhttp_max_connections = 100\nhttp_max_anonymous_per_peer = 100\n",
    )
    .unwrap();
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &["--config", config.to_str().unwrap()]);
    let address = sim.url.trim_start_matches("http://").to_string();
    // 150 connections that never send a byte: 100 are held until the header timeout, the rest
    // closed at once, each for a newer one (the one that has waited longest goes). The timeout
    // is long against the time 150 threads take to connect on a busy machine, so that one
    // closed for a newcomer is never as old as one the timeout closed.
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
    let at_once = after.iter().filter(|t| t.as_millis() < 1500).count();
    let at_timeout = after.iter().filter(|t| t.as_millis() >= 1900).count();
    assert!(at_once >= 40 && at_timeout >= 90 && at_once + at_timeout == 150, "closed at {after:?}");
    // With the silent ones gone the service answers.
    let answer = ureq::get(&format!("{}/healthz", sim.url)).call().unwrap().into_string().unwrap();
    assert_eq!(answer, "ok\n");
}

#[test]
fn idle_streams_of_a_finished_thousand_batch_job_hold_little_memory_and_go_with_their_clients() {
    let dir = scratch("hardening_idle_streams");
    let (process, sim) = start_service("s2-sim", &dir.join("sim"), &[]);
    // 1000 batches of 40 neurons × 100 steps: about 4 M spikes (48 MB of batches) in the store.
    let job = always_firing(40, 100_000, 100, true);
    let id = submit(&sim, &job).id;
    let done = wait_for(&sim.client(), &id, |s| s.state.is_terminal());
    assert_eq!((done.state, done.batches), (JobState::Completed, 1000), "{done:?}");
    let rss = |process: &Running| {
        let status = std::fs::read_to_string(format!("/proc/{}/status", process.0.id())).unwrap();
        let line = status.lines().find(|l| l.starts_with("VmRSS:")).unwrap().to_string();
        line.split_whitespace().nth(1).unwrap().parse::<u64>().unwrap() * 1024
    };
    let before = rss(&process);
    // 20 clients ask for the whole stream and read nothing.
    let address = sim.url.trim_start_matches("http://").to_string();
    let idle: Vec<std::net::TcpStream> = (0..20)
        .map(|_| {
            let mut stream = std::net::TcpStream::connect(&address).unwrap();
            let request =
                format!("GET /v1/jobs/{id}/spikes HTTP/1.1\r\nHost: s2\r\nAuthorization: Bearer {}\r\n\r\n", sim.token);
            std::io::Write::write_all(&mut stream, request.as_bytes()).unwrap();
            stream
        })
        .collect();
    std::thread::sleep(std::time::Duration::from_secs(1));
    let held = rss(&process).saturating_sub(before);
    println!("20 idle streams of a finished 1000-batch job hold {} MB", held >> 20);
    // Before, each held its job's every batch (about 58 MB).
    assert!(held < 100 << 20, "20 idle streams hold {} MB", held >> 20);
    drop(idle);
    std::thread::sleep(std::time::Duration::from_millis(500));
    // The service serves on, and a reading client gets every batch.
    let text = sim.request("GET", &format!("/v1/jobs/{id}/spikes?from_seq=990")).call().unwrap().into_string().unwrap();
    assert_eq!(text.lines().count(), 10);
}

#[test]
fn a_512_mb_zenoh_query_is_dropped_as_it_arrives_and_the_service_stays_small_and_serving() {
    use s2_client::JobService;
    use zenoh::Wait;
    let dir = scratch("hardening_zenoh_huge");
    let endpoint = format!("tcp/127.0.0.1:{}", s2_e2e::free_port());
    let (process, sim) = start_service("s2-sim", &dir.join("sim"), &["--zenoh-listen", &endpoint]);
    let client = s2_client::ZenohClient::connect(std::slice::from_ref(&endpoint), "s2/sim", &sim.token).unwrap();
    let session = zenoh::open(s2_client::session_config(None, &[], &[endpoint]).unwrap()).wait().unwrap();
    // A submission of 512 MB with a valid token: zenoh drops it while reassembling it.
    let started = std::time::Instant::now();
    let replies = session
        .get("s2/sim/submit")
        .payload(vec![0u8; 512 << 20])
        .attachment(sim.token.clone())
        .timeout(std::time::Duration::from_secs(5))
        .wait()
        .unwrap();
    // zenoh ends a query that times out with an error reply of its own.
    let answers = replies.iter().filter(|reply| reply.result().is_ok()).count();
    println!(
        "512 MB query: {answers} answers after {:?}, service peak RSS {} MB",
        started.elapsed(),
        peak_rss(&process) >> 20
    );
    assert_eq!(answers, 0, "the service took a 512 MB message");
    assert!(peak_rss(&process) < RSS_BOUND, "peak RSS {} MB", peak_rss(&process) >> 20);
    // It serves as before.
    let job: Job = codec::job_from_json(include_str!("../../../examples/wta5.json")).unwrap();
    let submitted = client.submit(&Submission::new(Target::Sim, job)).unwrap();
    assert_eq!(wait_for(&client, &submitted.id, |s| s.state.is_terminal()).state, JobState::Completed);
}

/// The resident memory of a running process now, in bytes (`VmRSS`), and its peak (`VmHWM`)
/// taken again from now on.
fn rss_now_and_reset_peak(process: &Running) -> u64 {
    let pid = process.0.id();
    std::fs::write(format!("/proc/{pid}/clear_refs"), "5").expect("reset the peak resident memory");
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let line = status.lines().find(|l| l.starts_with("VmRSS:")).expect("VmRSS in /proc/PID/status");
    line.split_whitespace().nth(1).unwrap().parse::<u64>().unwrap() * 1024
}

/// `count` fetches of `path` at once: each answer's length and checksum (FNV-1a).
fn fetch_at_once(service: &Endpoint, path: &str, count: usize) -> Vec<(usize, u64)> {
    use std::io::Read;
    let fetches: Vec<_> = (0..count)
        .map(|_| {
            let request = service.request("GET", path);
            std::thread::spawn(move || {
                let mut reader = request.call().unwrap().into_reader();
                let (mut length, mut hash, mut buffer) = (0, 0xcbf2_9ce4_8422_2325u64, vec![0u8; 1 << 16]);
                loop {
                    let n = reader.read(&mut buffer).unwrap();
                    if n == 0 {
                        return (length, hash);
                    }
                    length += n;
                    for &byte in &buffer[..n] {
                        hash = (hash ^ byte as u64).wrapping_mul(0x100_0000_01b3);
                    }
                }
            })
        })
        .collect();
    fetches.into_iter().map(|f| f.join().unwrap()).collect()
}

#[test]
fn large_results_fetched_at_once_are_answered_from_the_store_in_bounded_memory() {
    let dir = scratch("hardening_large_results");
    let (process, sim) = start_service("s2-sim", &dir.join("sim"), &[]);
    // 4 M recorded spikes (about 160 MB of JSON), each answer a page of batches at a time; and
    // 4096 voltage traces of 2400 steps (a 39 MB record, some 100 MB of JSON), which answers
    // hold whole while they last: no more at once than the answers' budget (256 MiB) holds.
    let spikes = always_firing(4096, 1000, 100, true);
    let mut voltages = always_firing(4096, 2400, 1000, false);
    voltages.network.populations[0].record.voltages = s2_proto::job::VoltageRecord::All;
    // Bounds: a fifth of one whole answer for the eight spike answers together (each of them
    // whole in memory would be 1.7 GB); the answers' budget for the voltages.
    for (job, what, count, bound) in [(spikes, "spikes", 8, 160u64 << 20), (voltages, "voltages", 4, 256 << 20)] {
        let id = submit(&sim, &job).id;
        let done = wait_for(&sim.client(), &id, |s| s.state.is_terminal());
        assert_eq!(done.state, JobState::Completed, "{done:?}");
        let path = format!("/v1/jobs/{id}/result");
        let before = rss_now_and_reset_peak(&process);
        let started = std::time::Instant::now();
        let answers = fetch_at_once(&sim, &path, count);
        let took = started.elapsed();
        let growth = peak_rss(&process).saturating_sub(before);
        println!(
            "{what}: {count} × {} MB answers at once in {took:.1?}; the service from {} MB grew by {} MB",
            answers[0].0 >> 20,
            before >> 20,
            growth >> 20
        );
        assert!(answers.iter().all(|a| *a == answers[0]), "every answer is the same: {answers:?}");
        assert!(growth < bound, "{what}: grew by {} MB", growth >> 20);
        // The answer is the result: as JSON whole, and as NDJSON records.
        let whole: s2_proto::RunResult = codec::from_json(&service_text(&sim, &path, "application/json")).unwrap();
        assert_eq!(whole.summary.total_spikes, 4096 * u64::from(job.run.steps));
        let records = service_text(&sim, &path, "application/x-ndjson");
        let from_records = s2_proto::RunResult::from_records(
            records.lines().map(|l| codec::from_json::<s2_proto::StreamRecord>(l).unwrap()),
        )
        .unwrap();
        assert!(from_records == whole, "NDJSON and JSON give the same result");
    }
}
