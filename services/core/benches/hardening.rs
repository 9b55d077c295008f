//! What a shared service costs under its users' worst: resident memory and store size under a
//! runaway job, other jobs' throughput with 500 idle spike streams (against none, in the same
//! run), and the store's size under 1000-job loads with the retention applied between them.
//!
//! `cargo bench -p s2-core --bench hardening`

mod common;

use s2_core::service::Settings;
use s2_engine::testgen::always_firing;
use s2_proto::{codec, Job};
use std::io::Read;
use std::time::{Duration, Instant};

/// Seconds to run `jobs` small jobs one after another.
fn small_jobs(api: &common::Api, jobs: usize) -> f64 {
    let tiny: Job = codec::job_from_json(include_str!("../../../examples/self_exciting.json")).unwrap();
    let started = Instant::now();
    for _ in 0..jobs {
        let id = api.submit(&tiny).id;
        api.wait(&id);
    }
    started.elapsed().as_secs_f64()
}

fn main() {
    // The runaway: 4096 always-firing neurons for 10^7 steps, stopped by its spike limit.
    let bench = common::start("runaway", 1, Settings::default());
    let before = common::rss_mb();
    for batch_steps in [100, 10_000_000] {
        let started = Instant::now();
        let status = bench.api.wait(&bench.api.submit(&always_firing(4096, 10_000_000, batch_steps, true)).id);
        println!(
            "runaway job, batches of {batch_steps} steps: {:?} ({}) after {:.2} s; peak RSS {} MB (idle {before} MB); store {:.1} MB",
            status.state,
            status.reason.map_or("", |r| r.as_str()),
            started.elapsed().as_secs_f64(),
            common::peak_rss_mb(),
            bench.store_bytes() as f64 / 1e6
        );
    }
    drop(bench);

    // Idle streams: 500 followers of a job that makes nothing (it waits for its owner), while
    // small jobs run on the other worker, against the same small jobs without the followers.
    let bench = common::start("idle", 2, Settings::default());
    // A live job whose owner never comes holds its worker, silent, for its lease.
    let waiting = s2_proto::service::Submission {
        live: Some(s2_proto::live::Live { lease_ms: 120_000, ..Default::default() }),
        owner: "bench".into(),
        ..s2_proto::service::Submission::new(s2_proto::service::Target::Sim, always_firing(16, 1_000_000, 1000, true))
    };
    let text =
        bench.api.request("POST", "/v1/jobs").send_string(&codec::to_json(&waiting)).unwrap().into_string().unwrap();
    let quiet = codec::from_json::<s2_proto::service::JobStatus>(&text).unwrap().id;
    small_jobs(&bench.api, 20);
    let open_streams = || -> Vec<std::net::TcpStream> {
        let streams = (0..500)
            .map(|_| {
                let mut stream = std::net::TcpStream::connect(bench.listener_addr).unwrap();
                let bearer = &bench.api.bearer;
                let request =
                    format!("GET /v1/jobs/{quiet}/spikes HTTP/1.1\r\nHost: bench\r\nAuthorization: {bearer}\r\n\r\n");
                std::io::Write::write_all(&mut stream, request.as_bytes()).unwrap();
                stream
            })
            .collect();
        std::thread::sleep(Duration::from_millis(300));
        streams
    };
    // Alternating, so that drift (the store growing) falls on both sides alike.
    let (mut alone, mut beside) = (Vec::new(), Vec::new());
    let mut rss_with_streams = 0;
    for _ in 0..3 {
        alone.push(small_jobs(&bench.api, 100));
        let streams = open_streams();
        rss_with_streams = rss_with_streams.max(common::rss_mb());
        beside.push(small_jobs(&bench.api, 100));
        drop(streams);
        std::thread::sleep(Duration::from_millis(300));
    }
    let (alone_s, beside_s): (f64, f64) = (alone.iter().sum(), beside.iter().sum());
    println!(
        "3 × 100 small jobs: {alone_s:.2} s without followers, {beside_s:.2} s with 500 idle streams of a waiting job open (ratio {:.2}; rounds {alone:.2?} / {beside:.2?}); RSS with the streams {rss_with_streams} MB",
        beside_s / alone_s
    );
    let mut cancel = bench.api.request("DELETE", &format!("/v1/jobs/{quiet}")).call().unwrap().into_reader();
    let _ = cancel.read_to_end(&mut Vec::new());
    drop(bench);

    // 1000-job loads with a retention of nothing between them: the store stops growing.
    let bench = common::start("load", 2, Settings { retention: Some(Duration::ZERO), ..Settings::default() });
    let job: Job = codec::job_from_json(include_str!("../../../examples/wta5.json")).unwrap();
    for round in 1..=3 {
        let ids: Vec<String> = (0..1000).map(|_| bench.api.submit(&job).id).collect();
        assert!(ids.iter().all(|id| bench.completed(id)));
        let full = bench.store_bytes();
        let deleted = bench.service.compact().unwrap();
        println!(
            "1000-job load {round}: store {:.1} MB with the jobs, {deleted} deleted by the retention, {:.1} MB after",
            full as f64 / 1e6,
            bench.store_bytes() as f64 / 1e6
        );
    }
}
