//! Hostile input: a random corpus of malformed submissions and live inputs, and the refusals
//! they get, small, in JSON and naming the field.

use super::*;

/// A small deterministic generator for the corpus (xorshift64*).
struct Random(u64);

impl Random {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// `value` with one random part broken: a field gone, a value of the wrong type or out of
/// range, or an array grown large.
fn break_one(value: &mut serde_json::Value, random: &mut Random) {
    use serde_json::Value;
    let replacements = [
        json!(null),
        json!(-1),
        json!(4_294_967_296u64),
        json!(1e308),
        json!("x"),
        json!([]),
        json!({}),
        json!(true),
        json!(vec![7; 20_000]),
    ];
    let mut at = value;
    loop {
        let children = match at {
            Value::Object(map) if !map.is_empty() => map.len(),
            Value::Array(list) if !list.is_empty() => list.len(),
            _ => 0,
        };
        // Stop here (at random, or at a leaf) and break this part.
        if children == 0 || random.below(3) == 0 {
            match random.below(4) {
                0 => {
                    if let Value::Object(map) = at {
                        let key = map.keys().nth(random.below(map.len().max(1))).cloned();
                        if let Some(key) = key {
                            map.remove(&key);
                            return;
                        }
                    }
                    *at = replacements[random.below(replacements.len())].clone();
                }
                _ => *at = replacements[random.below(replacements.len())].clone(),
            }
            return;
        }
        let k = random.below(children);
        at = match at {
            Value::Object(map) => map.values_mut().nth(k).unwrap(),
            Value::Array(list) => &mut list[k],
            _ => unreachable!(),
        };
    }
}

#[test]
fn a_random_corpus_of_malformed_submissions_and_inputs_gets_small_refusals_and_leaves_the_service_well() {
    use zenoh::Wait;
    let dir = scratch("hardening_corpus");
    let endpoint = format!("tcp/127.0.0.1:{}", s2_e2e::free_port());
    let (process, sim) = start_service("s2-sim", &dir.join("sim"), &["--zenoh-listen", &endpoint]);
    let session =
        zenoh::open(s2_client::session_config(None, &[], std::slice::from_ref(&endpoint)).unwrap()).wait().unwrap();
    let valid: serde_json::Value = serde_json::from_str(&format!(
        r#"{{"target": "sim", "job": {}}}"#,
        include_str!("../../../examples/wta5.json")
    ))
    .unwrap();
    // A live job that waits (its owner never comes within a long lease) takes the inputs.
    let mut live = valid.clone();
    live["live"] = json!({"lease_ms": 60000});
    live["job"]["run"]["steps"] = json!(1_000_000);
    let live = sim.request("POST", "/v1/jobs").send_string(&live.to_string()).unwrap().into_string().unwrap();
    let live_id = serde_json::from_str::<serde_json::Value>(&live).unwrap()["id"].as_str().unwrap().to_string();

    let mut random = Random(0x5eed_1234_abcd_0001);
    let (mut refused, mut accepted, mut largest) = (0, 0, 0);
    let mut check = |status: u16, body: &[u8], what: &str| {
        largest = largest.max(body.len());
        assert!(body.len() <= 64 << 10, "{what}: a {} byte answer", body.len());
        if status < 300 {
            accepted += 1;
        } else {
            refused += 1;
            let refusal: s2_proto::service::ApiError = serde_json::from_slice(body).unwrap_or_else(|e| {
                panic!("{what}: {status} is not an ApiError ({e}): {}", String::from_utf8_lossy(body))
            });
            assert!(!refusal.message.is_empty(), "{what}");
        }
    };
    for case in 0..400 {
        let mut broken = valid.clone();
        for _ in 0..=random.below(3) {
            break_one(&mut broken, &mut random);
        }
        let mut text = broken.to_string().into_bytes();
        if case % 7 == 0 {
            text.truncate(random.below(text.len().max(1)));
        }
        let (path, body) =
            if case % 2 == 0 { ("/v1/jobs".to_string(), text) } else { (format!("/v1/jobs/{live_id}/input"), text) };
        let (status, text) = answer(sim.request("POST", &path), Some(&body));
        if path.ends_with("/input") && status == 202 {
            continue;
        }
        check(status, text.as_bytes(), &format!("case {case} {path}"));
    }
    // Postcard and garbage over zenoh, with the token.
    let valid_postcard = codec::to_postcard(&codec::from_json::<Submission>(&valid.to_string()).unwrap());
    for case in 0..200 {
        let mut payload = valid_postcard.clone();
        match case % 3 {
            0 => payload.truncate(random.below(payload.len())),
            1 => {
                for _ in 0..=random.below(8) {
                    let at = random.below(payload.len());
                    payload[at] = random.next() as u8;
                }
            }
            _ => payload = (0..random.below(4096)).map(|_| random.next() as u8).collect(),
        }
        let replies = session.get("s2/sim/submit").payload(payload).attachment(sim.token.clone()).wait().unwrap();
        let reply = replies.recv_timeout(std::time::Duration::from_secs(10)).unwrap().expect("an answer");
        let bytes = match reply.result() {
            Ok(sample) => sample.payload().to_bytes().into_owned(),
            Err(error) => error.payload().to_bytes().into_owned(),
        };
        assert!(bytes.len() <= 64 << 10, "zenoh case {case}: a {} byte answer", bytes.len());
        match codec::from_postcard::<s2_proto::zenoh_api::Answer>(&bytes).unwrap() {
            s2_proto::zenoh_api::Answer::Job(_) => accepted += 1,
            s2_proto::zenoh_api::Answer::Error(_) => refused += 1,
            other => panic!("zenoh case {case}: {other:?}"),
        }
    }
    println!(
        "{refused} refused, {accepted} accepted, largest HTTP answer {largest} bytes, peak RSS {} MB",
        peak_rss(&process) >> 20
    );
    assert!(refused > 400, "the corpus is mostly malformed: {refused} refused");
    assert!(peak_rss(&process) < RSS_BOUND);
    assert_eq!(ureq::get(&format!("{}/healthz", sim.url)).call().unwrap().into_string().unwrap(), "ok\n");
}

#[test]
fn refusals_are_small_json_and_name_the_field_and_from_seq_past_the_end_gives_nothing() {
    let dir = scratch("hardening_refusals");
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &[]);
    let refusal = |(status, text): (u16, String)| -> (u16, s2_proto::service::ApiError, usize) {
        let error = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{status} {text}: {e}"));
        (status, error, text.len())
    };
    // A job of 340,000 bad synapses (about 14 MB): the first 100 problems and the count.
    let synapses: Vec<String> =
        (0..340_000).map(|i| format!(r#"{{"pre":0,"post":{},"weight":1,"delay":1}}"#, 1_000_000 + i)).collect();
    let job = format!(
        r#"{{"target":"sim","job":{{"format":1,"network":{{"populations":[{{"name":"p","size":4,"model":"lif"}}],
        "projections":[{{"pre":"p","post":"p","receptor":"exc","connector":{{"list":[{}]}}}}]}},"run":{{"steps":10}}}}}}"#,
        synapses.join(",")
    );
    assert!(job.len() > 13 << 20 && job.len() < 16 << 20, "{} bytes", job.len());
    let (status, error, size) = refusal(answer(sim.request("POST", "/v1/jobs"), Some(job.as_bytes())));
    assert_eq!((status, error.code.as_str()), (400, "invalid_job"));
    assert!(size < 64 << 10, "a {size} byte answer");
    assert!(error.message.ends_with("… and 339900 more problem(s)"), "{}", &error.message[error.message.len() - 80..]);
    assert_eq!(error.field.as_deref(), Some("job.network.projections[0].connector.list[0].post"));

    // Decoding errors name the field; query strings, routes and methods refuse in JSON too.
    let wrong_type = br#"{"target":"sim","job":{"format":1,"network":{"populations":[{"name":"p","size":"four","model":"lif"}]},"run":{"steps":10}}}"#;
    let (status, error, _) = refusal(answer(sim.request("POST", "/v1/jobs"), Some(wrong_type)));
    assert_eq!((status, error.field.as_deref()), (400, Some("job.network.populations[0].size")), "{error:?}");
    let (status, error, _) = refusal(answer(sim.request("GET", "/v1/jobs?state=bogus&owner"), None));
    assert_eq!((status, error.code.as_str()), (400, "bad_request"));
    let (status, error, _) = refusal(answer(sim.request("GET", "/v1/jobs/x/spikes?from_seq=-1"), None));
    assert_eq!((status, error.code.as_str()), (400, "bad_request"));
    let (status, error, _) = refusal(answer(sim.request("GET", "/v1/nowhere"), None));
    assert_eq!((status, error.code.as_str()), (404, "not_found"));
    let (status, error, _) = refusal(answer(sim.request("PATCH", "/v1/jobs"), None));
    assert_eq!((status, error.code.as_str()), (405, "method_not_allowed"));
    // A job id that is not UTF-8 is refused in JSON, naming it, on every route that takes one.
    for path in ["/v1/jobs/%FF", "/v1/jobs/%C3%28/spikes", "/v1/jobs/%FF/result", "/v1/jobs/%FF/trajectory"] {
        let (status, error, _) = refusal(answer(sim.request("GET", path), None));
        assert_eq!((status, error.code.as_str(), error.field.as_deref()), (400, "bad_request", Some("id")), "{path}");
    }
    // A job's name is bounded, and a refusal does not echo a long one.
    let mut named: serde_json::Value =
        serde_json::from_str(&format!(r#"{{"target":"sim","job":{}}}"#, include_str!("../../../examples/wta5.json")))
            .unwrap();
    named["job"]["name"] = json!("n".repeat(1 << 20));
    let (status, error, size) = refusal(answer(sim.request("POST", "/v1/jobs"), Some(named.to_string().as_bytes())));
    assert_eq!((status, error.field.as_deref()), (400, Some("job.name")), "{error:?}");
    assert!(size < 1024, "a {size} byte answer");

    // An owner's name is a chunk of zenoh keys: an admin cannot submit for `ada/*`.
    let small = format!(r#"{{"target":"sim","job":{}}}"#, include_str!("../../../examples/wta5.json"));
    let mut foreign: serde_json::Value = serde_json::from_str(&small).unwrap();
    foreign["owner"] = json!("ada/*");
    let (status, error, _) = refusal(answer(sim.request("POST", "/v1/jobs"), Some(foreign.to_string().as_bytes())));
    assert_eq!((status, error.code.as_str(), error.field.as_deref()), (400, "bad_request", Some("owner")), "{error:?}");

    // A live job's input is bounded like any body.
    let mut live: serde_json::Value = serde_json::from_str(&small).unwrap();
    live["live"] = json!({"lease_ms": 60000});
    let (_, text) = answer(sim.request("POST", "/v1/jobs"), Some(live.to_string().as_bytes()));
    let live_id = serde_json::from_str::<serde_json::Value>(&text).unwrap()["id"].as_str().unwrap().to_string();
    // Just over the limit: the service reads it all before it answers, so the answer is not lost to
    // a connection reset while the client is still sending.
    let flood = vec![b' '; (1 << 20) + 1];
    let (status, error, _) = refusal(answer(sim.request("POST", &format!("/v1/jobs/{live_id}/input")), Some(&flood)));
    assert_eq!((status, error.code.as_str()), (413, "too_large"));

    // Streams from past the last batch give nothing, never batch 0; past the store's 63 bits
    // of sequence numbers, a refusal naming the field.
    let (_, text) = answer(sim.request("POST", "/v1/jobs"), Some(small.as_bytes()));
    let id = serde_json::from_str::<serde_json::Value>(&text).unwrap()["id"].as_str().unwrap().to_string();
    wait_for(&sim.client(), &id, |s| s.state.is_terminal());
    for from_seq in ["9223372036854775808", "18446744073709551615"] {
        let request = sim.request("GET", &format!("/v1/jobs/{id}/spikes?from_seq={from_seq}"));
        let (status, error, _) = refusal(answer(request, None));
        assert_eq!((status, error.code.as_str(), error.field.as_deref()), (400, "bad_request", Some("from_seq")));
    }
    for from_seq in ["3", "9223372036854775807"] {
        let (status, text) = answer(sim.request("GET", &format!("/v1/jobs/{id}/spikes?from_seq={from_seq}")), None);
        assert_eq!(status, 200);
        let first = text.lines().next().map(|l| codec::from_json::<StreamRecord>(l).unwrap());
        match (from_seq, first) {
            ("3", Some(StreamRecord::Batch(batch))) => assert_eq!(batch.seq, 3),
            ("3", other) => panic!("from_seq 3 gave {other:?}"),
            (_, None) => {}
            (_, Some(record)) => panic!("from_seq {from_seq} gave {record:?}"),
        }
    }
}
