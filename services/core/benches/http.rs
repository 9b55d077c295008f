//! Service figures over loopback HTTP, with the simulation service in-process:
//! submit → first spike latency for a small job, spike streaming rate to one HTTP client (live and
//! replayed), and queue throughput with 1,000 small jobs.
//!
//! `cargo bench -p s2-core --bench http`

mod common;

use common::Api;
use s2_client::JobService;
use s2_engine::seqgen::{design, SeqGenParams};
use s2_proto::service::{JobState, JobStatus, Submission, Target};
use s2_proto::{codec, Job, StreamRecord};
use std::io::BufRead;
use std::time::{Duration, Instant};

/// Stream a job's batches; returns (time to the first batch, spikes, time to the end).
fn stream(api: &Api, id: &str, started: Instant) -> (Duration, usize, Duration) {
    let response = api.request("GET", &format!("/v1/jobs/{id}/spikes")).call().unwrap();
    let mut first = None;
    let mut spikes = 0;
    for line in std::io::BufReader::new(response.into_reader()).lines() {
        let line = line.unwrap();
        if let StreamRecord::Batch(batch) = codec::from_json::<StreamRecord>(&line).unwrap() {
            first.get_or_insert_with(|| started.elapsed());
            spikes += batch.spikes.len();
        }
    }
    (first.unwrap_or_default(), spikes, started.elapsed())
}

fn percentile(mut values: Vec<f64>, p: f64) -> f64 {
    values.sort_by(f64::total_cmp);
    values[((values.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let workers = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    let bench = common::start("http", workers, Default::default());
    let (api, service) = (&bench.api, bench.service.clone());
    let token = service.auth.local_token().unwrap().to_string();
    let zenoh_port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let endpoint = format!("tcp/127.0.0.1:{zenoh_port}");
    let config = s2_core::config::Config { zenoh_listen: Some(vec![endpoint.clone()]), ..Default::default() };
    bench.runtime.block_on(s2_core::program::start_zenoh(service, &config, &endpoint, "s2/bench")).unwrap();

    let small: Job = codec::job_from_json(include_str!("../../../examples/wta5.json")).unwrap();
    let latencies: Vec<f64> = (0..50)
        .map(|_| {
            let started = Instant::now();
            let status = api.submit(&small);
            stream(api, &status.id, started).0.as_secs_f64() * 1e3
        })
        .collect();
    println!(
        "submit → first spike batch (5-node WTA, 200 steps, 50 jobs): median {:.2} ms, p90 {:.2} ms",
        percentile(latencies.clone(), 0.5),
        percentile(latencies, 0.9)
    );

    let mut big = design(&SeqGenParams::sized(512, 100_000)).unwrap().job;
    big.run.batch_steps = 1000;
    let started = Instant::now();
    let status = api.submit(&big);
    let (_, spikes, live) = stream(api, &status.id, started);
    println!(
        "live stream (N = 512, 100,000 steps, batches of 1000 steps): {spikes} spikes in {:.2} s = {:.2} M spikes/s (simulation included)",
        live.as_secs_f64(),
        spikes as f64 / live.as_secs_f64() / 1e6
    );
    let started = Instant::now();
    let (_, replayed, replay) = stream(api, &status.id, started);
    println!(
        "replayed stream of the same job: {replayed} spikes in {:.3} s = {:.2} M spikes/s",
        replay.as_secs_f64(),
        replayed as f64 / replay.as_secs_f64() / 1e6
    );

    let zenoh = s2_client::ZenohClient::connect(&[endpoint], "s2/bench", &token).unwrap();
    let started = Instant::now();
    let status =
        zenoh.submit(&Submission { owner: "bench".into(), ..Submission::new(Target::Sim, big.clone()) }).unwrap();
    let mut live_spikes = 0;
    zenoh.follow(&status.id, 0, &mut |batch| live_spikes += batch.spikes.len()).unwrap();
    let live = started.elapsed();
    println!(
        "zenoh subscriber, live (same job): {live_spikes} spikes in {:.2} s = {:.2} M spikes/s (simulation included)",
        live.as_secs_f64(),
        live_spikes as f64 / live.as_secs_f64() / 1e6
    );
    let started = Instant::now();
    let replayed: usize = zenoh.batches(&status.id, 0).unwrap().iter().map(|b| b.spikes.len()).sum();
    let replay = started.elapsed();
    println!(
        "zenoh, stored batches by query: {replayed} spikes in {:.3} s = {:.2} M spikes/s",
        replay.as_secs_f64(),
        replayed as f64 / replay.as_secs_f64() / 1e6
    );

    let tiny: Job = codec::job_from_json(include_str!("../../../examples/self_exciting.json")).unwrap();
    let started = Instant::now();
    let ids: Vec<String> = (0..1000).map(|_| api.submit(&tiny).id).collect();
    let submitted = started.elapsed();
    for id in &ids {
        loop {
            let text = api.request("GET", &format!("/v1/jobs/{id}")).call().unwrap().into_string().unwrap();
            let status: JobStatus = codec::from_json(&text).unwrap();
            if status.state == JobState::Completed {
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let total = started.elapsed();
    println!(
        "queue: 1000 small jobs submitted in {:.2} s ({:.0} submits/s), all completed after {:.2} s ({:.0} jobs/s)",
        submitted.as_secs_f64(),
        1000.0 / submitted.as_secs_f64(),
        total.as_secs_f64(),
        1000.0 / total.as_secs_f64()
    );
}
