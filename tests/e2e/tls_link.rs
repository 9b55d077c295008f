//! zenoh's TLS link as every s2gate program links it (`services/patched/zenoh-link-tls`): both
//! directions of each link busy at once, as a router carrying a live job's spikes one way and
//! its inputs and answers the other is. The registry's 1.10.2 read and wrote one TLS stream from
//! two threads (eclipse-zenoh/zenoh#2557) and aborted on a corrupted allocation under such load;
//! here every message must arrive whole, and the process live to count them.

use s2_e2e::lab_router::certificates;
use s2_e2e::{free_port, scratch};
use serde_json::json;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// How long both clients publish at full speed.
const BUSY: Duration = Duration::from_secs(4);
/// Each message's size: several TLS records, so reads and writes of one link overlap.
const PAYLOAD: usize = 48 * 1024;

#[test]
fn a_tls_link_read_and_written_at_once_at_full_speed_carries_every_message_whole() {
    let dir = scratch("tls_link");
    certificates(&dir, &["router", "left", "right"]);
    let at = |file: &str| dir.join(file).display().to_string();
    let endpoint = format!("tls/127.0.0.1:{}", free_port());
    let config = |value: serde_json::Value| zenoh::Config::from_json5(&value.to_string()).unwrap();
    let router = zenoh::open(config(json!({
        "mode": "router",
        "listen": {"endpoints": [endpoint]},
        "connect": {"endpoints": []},
        "scouting": {"multicast": {"enabled": false}},
        "transport": {"link": {"tls": {
            "root_ca_certificate": at("ca.pem"),
            "listen_private_key": at("router.key"),
            "listen_certificate": at("router.pem"),
            "enable_mtls": true,
        }}},
    })))
    .wait()
    .unwrap();
    let client = |name: &str| {
        zenoh::open(config(json!({
            "mode": "client",
            "connect": {"endpoints": [endpoint]},
            "scouting": {"multicast": {"enabled": false}},
            "transport": {"link": {"tls": {
                "root_ca_certificate": at("ca.pem"),
                "enable_mtls": true,
                "connect_private_key": at(&format!("{name}.key")),
                "connect_certificate": at(&format!("{name}.pem")),
            }}},
        })))
        .wait()
        .unwrap()
    };
    let (left, right) = (client("left"), client("right"));

    // Each side hears the other's key and checks every message it gets.
    let listen = |session: &zenoh::Session, key: &str| {
        let (count, damaged) = (Arc::new(AtomicU64::new(0)), Arc::new(AtomicU64::new(0)));
        let (counted, seen_damaged) = (count.clone(), damaged.clone());
        let subscriber = session
            .declare_subscriber(key)
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                let first = bytes.first().copied().unwrap_or(0);
                if bytes.len() != PAYLOAD || bytes.iter().any(|&b| b != first) {
                    seen_damaged.fetch_add(1, Ordering::Relaxed);
                }
                counted.fetch_add(1, Ordering::Relaxed);
            })
            .wait()
            .unwrap();
        (subscriber, count, damaged)
    };
    let (_left_hears, left_count, left_damaged) = listen(&left, "tls_link/to_left");
    let (_right_hears, right_count, right_damaged) = listen(&right, "tls_link/to_right");
    let matched = |session: &zenoh::Session, key: &'static str| {
        let publisher =
            session.declare_publisher(key).congestion_control(zenoh::qos::CongestionControl::Block).wait().unwrap();
        let started = Instant::now();
        while !publisher.matching_status().wait().unwrap().matching() {
            assert!(started.elapsed() < Duration::from_secs(10), "{key}: the subscriber never became known");
            std::thread::sleep(Duration::from_millis(20));
        }
        publisher
    };
    let (to_right, to_left) = (matched(&left, "tls_link/to_right"), matched(&right, "tls_link/to_left"));

    let stop = Arc::new(AtomicBool::new(false));
    let publish = |publisher: zenoh::pubsub::Publisher<'static>| {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let mut sent = 0u64;
            while !stop.load(Ordering::Relaxed) {
                let payload = vec![(sent % 251) as u8; PAYLOAD];
                publisher.put(payload).wait().unwrap();
                sent += 1;
            }
            sent
        })
    };
    let (rightward, leftward) = (publish(to_right), publish(to_left));
    std::thread::sleep(BUSY);
    stop.store(true, Ordering::Relaxed);
    let (sent_right, sent_left) = (rightward.join().unwrap(), leftward.join().unwrap());

    // Reliable links deliver all that was put; give the last messages a moment to arrive.
    let deadline = Instant::now() + Duration::from_secs(10);
    while (right_count.load(Ordering::Relaxed), left_count.load(Ordering::Relaxed)) != (sent_right, sent_left) {
        assert!(
            Instant::now() < deadline,
            "messages lost: right heard {} of {sent_right}, left {} of {sent_left}",
            right_count.load(Ordering::Relaxed),
            left_count.load(Ordering::Relaxed)
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!((right_damaged.load(Ordering::Relaxed), left_damaged.load(Ordering::Relaxed)), (0, 0));
    assert!(sent_right > 100 && sent_left > 100, "too little traffic to mean anything: {sent_right} and {sent_left}");
    drop((left, right));
    router.close().wait().unwrap();
}
