//! The closed loop through the ROS 2 bridge at 1 ms pacing, beside the native zenoh path in the
//! same run: a ROS 2 node publishes an injection on the bridge's `~/inject` and waits for the
//! first `~/spike_counts` in which the relay neuron fired (it fires one step after the injected
//! spike); the native path sends the same injection with `ZenohClient` and waits for the first
//! spike batch with a spike. Median and p99 of each, the simulation service in-process, over
//! loopback.
//!
//! `cargo bench -p s2-ros --bench round_trip` (S2_BENCH_ROS_S sets each path's length, default 20 s).

use s2_client::ZenohClient;
use s2_core::program::start_in_process;
use s2_core::runner::{Runner, SimRunner};
use s2_proto::live::{Inject, Live, LiveInput};
use s2_proto::service::{Submission, Target};
use s2_proto::{codec, Job};
use s2_ros::bridge::Settings;
use s2_ros::graph::Qos;
use s2_ros::msgs::{MultiArrayLayout, UInt32MultiArray};
use s2_ros::node::Node;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// `examples/relay.json`, a batch per step: the spike source `input` and the `relay` neuron.
fn relay_submission(steps: u32) -> Submission {
    let mut job: Job = codec::job_from_json(include_str!("../../../examples/relay.json")).expect("the relay job");
    job.run.steps = steps;
    job.run.batch_steps = 1;
    let live = Live { tick_us: Some(1000), lease_ms: 2000, seqgen: None };
    Submission { live: Some(live), ..Submission::new(Target::Sim, job) }
}

fn percentile(mut values: Vec<f64>, p: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    values[((values.len() - 1) as f64 * p).round() as usize]
}

fn report(path: &str, trials: &[f64]) {
    println!(
        "{path}: round trip at 1 ms pacing (input published → first output that depends on it), {} trials: median {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        trials.len(),
        percentile(trials.to_vec(), 0.5),
        percentile(trials.to_vec(), 0.99),
        percentile(trials.to_vec(), 1.0)
    );
}

/// Trials until `seconds` have passed: `trial` sends and returns when the answer came (or
/// `None` if it never did).
fn trials(seconds: u64, mut trial: impl FnMut() -> Option<Duration>) -> Vec<f64> {
    let started = Instant::now();
    let mut times = Vec::new();
    while started.elapsed() < Duration::from_secs(seconds) {
        match trial() {
            Some(took) => times.push(took.as_secs_f64() * 1e3),
            None => break,
        }
        std::thread::sleep(Duration::from_millis(7));
    }
    times
}

fn main() {
    let data = std::env::temp_dir().join(format!("s2-bench-ros-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&data);
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let runners: Vec<(Arc<dyn Runner>, Vec<Target>)> = vec![(Arc::new(SimRunner), vec![Target::Sim])];
    let (service, endpoint, token) =
        start_in_process(&runtime, ("bench", &data, "ros.sqlite"), runners, "s2/bench").unwrap();
    let seconds: u64 = std::env::var("S2_BENCH_ROS_S").ok().and_then(|s| s.parse().ok()).unwrap_or(20);
    let ticks = (seconds as u32 + 10) * 1000;

    // The native path: the robot's own ZenohClient.
    let client = ZenohClient::connect(std::slice::from_ref(&endpoint), "s2/bench", &token).unwrap();
    let mut job = client.start_live(&relay_submission(ticks)).unwrap();
    job.next_batch(Duration::from_secs(10)).unwrap().expect("the live job starts");
    let native = trials(seconds, || {
        while job.next_batch(Duration::ZERO).unwrap().is_some() {}
        let sent = Instant::now();
        job.send(None, LiveInput::Inject(Inject { population: "input".into(), neurons: vec![0] })).unwrap();
        loop {
            match job.next_batch(Duration::from_millis(500)).unwrap() {
                Some(batch) if !batch.spikes.is_empty() => return Some(sent.elapsed()),
                Some(_) => {}
                None => return None,
            }
        }
    });
    drop(job);
    report("native zenoh (ZenohClient)", &native);

    // Through the bridge: the bridge in a thread, a ROS 2 node of its own session beside it.
    let bridge_client = ZenohClient::connect(std::slice::from_ref(&endpoint), "s2/bench", &token).unwrap();
    let settings = Settings {
        domain: 0,
        namespace: "/".into(),
        node: "s2gate".into(),
        frame_id: "s2gate".into(),
        input_population: Some("input".into()),
        seed: 1,
    };
    let stop = Arc::new(AtomicBool::new(false));
    let bridge = {
        let stop = stop.clone();
        std::thread::spawn(move || s2_ros::bridge::run(&bridge_client, &relay_submission(ticks), &settings, &stop))
    };
    let session =
        zenoh::Wait::wait(zenoh::open(s2_client::session_config(None, &[], std::slice::from_ref(&endpoint)).unwrap()))
            .unwrap();
    let mut node = Node::new(&session, 0, "/", "bench_robot").unwrap();
    let (counts, heard) = std::sync::mpsc::channel::<UInt32MultiArray>();
    let _counts = node
        .subscription::<UInt32MultiArray>("/s2gate/spike_counts", Qos::TOPIC, move |message| {
            let _ = counts.send(message);
        })
        .unwrap();
    let inject = node.publisher::<UInt32MultiArray>("/s2gate/inject", Qos::TOPIC).unwrap();
    // The bridge is up once its counts come.
    heard.recv_timeout(Duration::from_secs(20)).expect("the bridge publishes");
    let relay_fired = |message: &UInt32MultiArray| message.data.get(3).is_some_and(|&spikes| spikes > 0);
    let bridged = trials(seconds, || {
        while heard.try_recv().is_ok() {}
        let sent = Instant::now();
        inject
            .publish(&UInt32MultiArray { layout: MultiArrayLayout { dim: Vec::new(), data_offset: 0 }, data: vec![0] })
            .unwrap();
        loop {
            match heard.recv_timeout(Duration::from_millis(500)) {
                Ok(message) if relay_fired(&message) => return Some(sent.elapsed()),
                Ok(_) => {}
                Err(_) => return None,
            }
        }
    });
    report("through the ROS 2 bridge (~/inject → ~/spike_counts)", &bridged);
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    let (status, counts) = bridge.join().unwrap().unwrap();
    println!("  the bridged run: {} ({:?}); {counts:?}", status.state.name(), status.live.map(|c| c.late_ticks));
    service.stop();
    let _ = std::fs::remove_dir_all(&data);
}
