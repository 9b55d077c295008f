//! The OpenAPI document against the service it describes: requests that provoke every answer of
//! every route, over loopback HTTP to an in-process service. Each answer's status must be
//! documented for its route and its body must validate against the documented schema; each
//! documented answer must be met (but 408 and 500, which no correct request provokes on purpose).

use s2_client::token::hash;
use s2_core::auth::Auth;
use s2_core::quota::Quotas;
use s2_core::runner::{Runner, SimRunner};
use s2_core::service::{Service, Settings};
use s2_core::store::Store;
use s2_proto::codec;
use s2_proto::service::Target;
use serde_json::{json, Value};
use std::collections::BTreeSet;
use std::sync::Arc;

/// One request: method, the documented path it exercises, the concrete path, token, body and
/// `Accept` header.
struct Call<'a> {
    method: &'a str,
    route: &'a str,
    path: String,
    token: Option<&'a str>,
    body: Option<(&'a str, Vec<u8>)>,
    accept: Option<&'a str>,
    /// Read only the answer's first server-sent event (the stream goes on).
    first_event: bool,
}

fn call<'a>(method: &'a str, route: &'a str, path: impl Into<String>, token: Option<&'a str>) -> Call<'a> {
    Call { method, route, path: path.into(), token, body: None, accept: None, first_event: false }
}

impl<'a> Call<'a> {
    fn json(mut self, body: &Value) -> Self {
        self.body = Some(("application/json", body.to_string().into_bytes()));
        self
    }
    fn bytes(mut self, content_type: &'a str, body: Vec<u8>) -> Self {
        self.body = Some((content_type, body));
        self
    }
    fn accept(mut self, accept: &'a str) -> Self {
        self.accept = Some(accept);
        self
    }
    fn first_event(mut self) -> Self {
        self.first_event = true;
        self
    }
}

/// The service under test and what the checks have met.
struct Harness {
    url: String,
    document: Value,
    /// (method, route, status) answers seen.
    met: BTreeSet<(String, String, u16)>,
}

impl Harness {
    /// Send `call`, check its answer against the document, and return (status, body).
    fn send(&mut self, call: Call) -> (u16, String) {
        let mut request = ureq::request(call.method, &format!("{}{}", self.url, call.path));
        if let Some(token) = call.token {
            request = request.set("authorization", &format!("Bearer {token}"));
        }
        if let Some(accept) = call.accept {
            request = request.set("accept", accept);
        }
        let outcome = match call.body {
            Some((content_type, body)) => request.set("content-type", content_type).send_bytes(&body),
            None => request.call(),
        };
        let response = match outcome {
            Ok(response) | Err(ureq::Error::Status(_, response)) => response,
            Err(e) => panic!("{} {}: {e}", call.method, call.path),
        };
        let status = response.status();
        let content_type = response.content_type().to_string();
        let body = if call.first_event && status == 200 {
            use std::io::BufRead;
            let mut reader = std::io::BufReader::new(response.into_reader());
            let mut event = String::new();
            while !event.ends_with("\n\n") {
                assert!(reader.read_line(&mut event).unwrap() > 0, "the stream ended: {event}");
            }
            event
        } else {
            response.into_string().unwrap()
        };
        let what = format!("{} {} → {status}", call.method, call.path);
        let documented =
            &self.document["paths"][call.route][call.method.to_lowercase()]["responses"][status.to_string()];
        assert!(documented.is_object(), "{what} is not documented for {}: {body}", call.route);
        match documented.get("content") {
            None => assert!(body.is_empty(), "{what} documents no body but gave {body}"),
            Some(content) => {
                // Media types compare without their parameters.
                let media = |key: &str| key.split(';').next().unwrap_or_default().trim().to_string();
                let schema =
                    content.as_object().unwrap().iter().find(|(key, _)| media(key) == content_type).map_or_else(
                        || panic!("{what}: {content_type} is not documented in {content}"),
                        |(_, entry)| entry["schema"].clone(),
                    );
                let values: Vec<Value> = match content_type.as_str() {
                    "application/json" => vec![serde_json::from_str(&body).unwrap()],
                    "application/x-ndjson" => body.lines().map(|line| serde_json::from_str(line).unwrap()).collect(),
                    // Each event as its fields, the data as text (the schema says what it holds).
                    "text/event-stream" => body
                        .split("\n\n")
                        .filter(|event| !event.trim().is_empty())
                        .map(|event| {
                            let fields = event.lines().filter_map(|line| line.split_once(": "));
                            Value::Object(fields.map(|(k, v)| (k.to_string(), Value::String(v.to_string()))).collect())
                        })
                        .collect(),
                    _ => vec![Value::String(body.clone())],
                };
                self.validate(&what, schema, &values);
            }
        }
        self.met.insert((call.method.to_lowercase(), call.route.to_string(), status));
        (status, body)
    }

    /// Every value validates against `schema`, whose references point into the document.
    fn validate(&self, what: &str, schema: Value, values: &[Value]) {
        let mut root = schema;
        root["components"] = self.document["components"].clone();
        let validator = jsonschema::validator_for(&root).unwrap_or_else(|e| panic!("{what}: the schema: {e}"));
        for value in values {
            let problems: Vec<String> =
                validator.iter_errors(value).map(|e| format!("{e} at {}", e.instance_path())).collect();
            assert!(problems.is_empty(), "{what}: the answer does not match its schema: {problems:?}\n{value}");
        }
    }

    /// The documented answers no request met.
    fn unmet(&self) -> Vec<String> {
        let mut unmet = Vec::new();
        for (route, item) in self.document["paths"].as_object().unwrap() {
            for (method, operation) in item.as_object().unwrap() {
                for status in operation["responses"].as_object().unwrap().keys() {
                    let status: u16 = status.parse().unwrap();
                    if ![408, 500].contains(&status) && !self.met.contains(&(method.clone(), route.clone(), status)) {
                        unmet.push(format!("{method} {route} {status}"));
                    }
                }
            }
        }
        unmet
    }
}

fn start(data: &std::path::Path) -> (tokio::runtime::Runtime, Arc<Service>, String) {
    std::fs::create_dir_all(data).unwrap();
    let tokens = data.join("tokens.toml");
    let mut text = String::new();
    for (user, role) in [("ana", "user"), ("root", "admin"), ("mon", "metrics")] {
        text.push_str(&format!("[[token]]\nuser = \"{user}\"\nrole = \"{role}\"\nsha256 = \"{}\"\n\n", hash(user)));
    }
    std::fs::write(&tokens, text).unwrap();
    let settings = Settings {
        auth: Auth::from_file(&tokens).unwrap(),
        quotas: Quotas { max_steps_per_job: Some(1000), ..Quotas::default() },
        ..Settings::default()
    };
    let runners: Vec<(Arc<dyn Runner>, Vec<Target>)> = vec![(Arc::new(SimRunner), vec![Target::Sim])];
    let service = Service::with("s2-sim", Store::open(&data.join("jobs.sqlite")).unwrap(), runners, settings);
    service.start().unwrap();
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let listener = runtime.block_on(tokio::net::TcpListener::bind("127.0.0.1:0")).unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    runtime.spawn(s2_core::program::serve_on(service.clone(), listener, Default::default(), std::future::pending()));
    (runtime, service, url)
}

fn wait_until_completed(harness: &mut Harness, id: &str) {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    loop {
        let (_, body) = harness.send(call("GET", "/v1/jobs/{id}", format!("/v1/jobs/{id}"), Some("ana")));
        let status: Value = serde_json::from_str(&body).unwrap();
        if status["state"] == "completed" {
            return;
        }
        assert!(std::time::Instant::now() < deadline, "{status}");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

#[test]
fn every_answer_is_documented_and_matches_its_schema_and_every_documented_answer_happens() {
    let data = std::env::temp_dir().join(format!("s2-openapi-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&data);
    let (_runtime, service, url) = start(&data);
    let document = serde_json::to_value(s2_core::http::openapi()).unwrap();
    let mut h = Harness { url, document, met: BTreeSet::new() };
    let (ana, root) = (Some("ana"), Some("root"));
    let job: Value = serde_json::from_str(include_str!("../../../../examples/wta5.json")).unwrap();
    let submission = |target: &str| json!({"target": target, "job": job});

    // The open routes; metrics for admins (with owners) and metrics tokens (without).
    h.send(call("GET", "/healthz", "/healthz", None));
    h.send(call("GET", "/metrics", "/metrics", root));
    let (_, text) = h.send(call("GET", "/metrics", "/metrics", Some("mon")));
    assert!(text.contains("s2_jobs{") && !text.contains("owner="), "{text}");
    assert_eq!(h.send(call("GET", "/metrics", "/metrics", ana)).0, 403);
    // The served document is every service's, its targets narrowed to this one's (sim only).
    let (_, text) = h.send(call("GET", "/v1/openapi.json", "/v1/openapi.json", None));
    let mut served: Value = serde_json::from_str(&text).unwrap();
    let every = h.document["components"]["schemas"]["Target"]["pattern"].clone();
    let narrowed = std::mem::replace(&mut served["components"]["schemas"]["Target"]["pattern"], every);
    assert_eq!((served, narrowed), (h.document.clone(), json!("^(sim)$")));

    // Without a token, every other /v1 route refuses.
    let anonymous = [
        ("GET", "/v1/board", "/v1/board"),
        ("GET", "/v1/jobs", "/v1/jobs"),
        ("POST", "/v1/jobs", "/v1/jobs"),
        ("POST", "/v1/map", "/v1/map"),
        ("GET", "/v1/jobs/{id}", "/v1/jobs/x"),
        ("DELETE", "/v1/jobs/{id}", "/v1/jobs/x"),
        ("GET", "/v1/jobs/{id}/spikes", "/v1/jobs/x/spikes"),
        ("GET", "/v1/jobs/{id}/result", "/v1/jobs/x/result"),
        ("POST", "/v1/jobs/{id}/input", "/v1/jobs/x/input"),
        ("PUT", "/v1/jobs/{id}/pin", "/v1/jobs/x/pin"),
        ("DELETE", "/v1/jobs/{id}/pin", "/v1/jobs/x/pin"),
        ("GET", "/v1/admin", "/v1/admin"),
        ("POST", "/v1/admin/{action}", "/v1/admin/pause"),
        ("GET", "/v1/admin/usage", "/v1/admin/usage"),
        ("GET", "/v1/lab", "/v1/lab"),
        ("GET", "/v1/lab/events", "/v1/lab/events"),
        ("POST", "/v1/seqgen", "/v1/seqgen"),
        ("GET", "/v1/jobs/{id}/spec", "/v1/jobs/x/spec"),
        ("GET", "/v1/jobs/{id}/trajectory", "/v1/jobs/x/trajectory"),
        ("GET", "/v1/sessions", "/v1/sessions"),
        ("POST", "/v1/sessions", "/v1/sessions"),
        ("GET", "/v1/sessions/{id}", "/v1/sessions/x"),
        ("DELETE", "/v1/sessions/{id}", "/v1/sessions/x"),
    ];
    for (method, route, path) in anonymous {
        assert_eq!(h.send(call(method, route, path, None)).0, 401);
        // A metrics token opens nothing else.
        assert_eq!(h.send(call(method, route, path, Some("mon"))).0, 403);
    }
    assert_eq!(h.send(call("GET", "/metrics", "/metrics", None)).0, 401);

    // A job runs to completion; its status, listing, spikes (NDJSON and SSE) and result.
    let (status, body) = h.send(call("POST", "/v1/jobs", "/v1/jobs", ana).json(&submission("sim")));
    assert_eq!(status, 201, "{body}");
    let id = serde_json::from_str::<Value>(&body).unwrap()["id"].as_str().unwrap().to_string();
    wait_until_completed(&mut h, &id);
    h.send(call("GET", "/v1/jobs", "/v1/jobs?state=completed", ana));
    assert_eq!(h.send(call("GET", "/v1/jobs", "/v1/jobs?state=bogus", ana)).0, 400);
    let (_, spikes) = h.send(call("GET", "/v1/jobs/{id}/spikes", format!("/v1/jobs/{id}/spikes"), ana));
    assert!(spikes.lines().count() > 0);
    let refused = call("GET", "/v1/jobs/{id}/spikes", format!("/v1/jobs/{id}/spikes?from_seq=-1"), ana);
    assert_eq!(h.send(refused).0, 400);
    let sse = call("GET", "/v1/jobs/{id}/spikes", format!("/v1/jobs/{id}/spikes?from_seq=1"), ana);
    assert!(h.send(sse.accept("text/event-stream")).1.starts_with("event: batch"));
    h.send(call("GET", "/v1/jobs/{id}/result", format!("/v1/jobs/{id}/result"), ana));
    let ndjson = call("GET", "/v1/jobs/{id}/result", format!("/v1/jobs/{id}/result"), ana);
    let (_, records) = h.send(ndjson.accept("application/x-ndjson"));
    assert!(records.starts_with("{\"type\":\"header\""), "{records}");
    let (_, spec) = h.send(call("GET", "/v1/jobs/{id}/spec", format!("/v1/jobs/{id}/spec"), ana));
    assert_eq!(serde_json::from_str::<Value>(&spec).unwrap()["name"], job["name"]);
    // wta5 has a WTA but no readout: not a sequence generator to decode.
    assert_eq!(h.send(call("GET", "/v1/jobs/{id}/trajectory", format!("/v1/jobs/{id}/trajectory"), ana)).0, 404);

    // A designed sequence generator: its job runs, and its trajectory decodes.
    let design = json!({"seqgen": {"nodes": 5, "steps": 600}, "shape": "circle"});
    let (status, body) = h.send(call("POST", "/v1/seqgen", "/v1/seqgen", ana).json(&design));
    assert_eq!(status, 200, "{body}");
    let designed: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(designed["targets"].as_array().map(Vec::len), Some(5));
    let (_, body) =
        h.send(call("POST", "/v1/jobs", "/v1/jobs", ana).json(&json!({"target": "sim", "job": designed["job"]})));
    let seqgen = serde_json::from_str::<Value>(&body).unwrap()["id"].as_str().unwrap().to_string();
    wait_until_completed(&mut h, &seqgen);
    let (_, body) = h.send(call("GET", "/v1/jobs/{id}/trajectory", format!("/v1/jobs/{seqgen}/trajectory"), ana));
    assert_eq!(serde_json::from_str::<Value>(&body).unwrap()["nodes"], json!(5));
    let too_big = json!({"seqgen": {"nodes": 5000}});
    let (status, body) = h.send(call("POST", "/v1/seqgen", "/v1/seqgen", ana).json(&too_big));
    assert_eq!((status, serde_json::from_str::<Value>(&body).unwrap()["field"].clone()), (400, json!("seqgen.nodes")));
    let costly = json!({"seqgen": {"nodes": 1024, "steps": 1000000}, "shape": "circle"});
    let (status, body) = h.send(call("POST", "/v1/seqgen", "/v1/seqgen", ana).json(&costly));
    assert_eq!((status, serde_json::from_str::<Value>(&body).unwrap()["field"].clone()), (400, json!("seqgen.steps")));
    // Refused before any tuning run: a per-node list of the wrong length, a T_ISI the rules
    // would simulate for minutes.
    for (design, field) in [
        (json!({"seqgen": {"nodes": 5, "dwell": [30.0, 30.0]}}), "seqgen.dwell"),
        (json!({"seqgen": {"nodes": 2, "steps": 1, "t_isi": 4_000_000_000u32}}), "seqgen.t_isi"),
    ] {
        let (status, body) = h.send(call("POST", "/v1/seqgen", "/v1/seqgen", ana).json(&design));
        assert_eq!((status, serde_json::from_str::<Value>(&body).unwrap()["field"].clone()), (400, json!(field)));
    }
    let huge = vec![b' '; (1 << 20) + 1];
    assert_eq!(h.send(call("POST", "/v1/seqgen", "/v1/seqgen", ana).bytes("application/json", huge)).0, 413);
    // One design of a user's at a time: a second, while the first runs, is refused.
    let slow = json!({"seqgen": {"nodes": 16, "steps": 101_000}, "shape": "circle"}).to_string();
    let mut refused = None;
    for _ in 0..20 {
        let (url, slow) = (format!("{}/v1/seqgen", h.url), slow.clone());
        let first =
            std::thread::spawn(move || ureq::post(&url).set("authorization", "Bearer ana").send_string(&slow).is_ok());
        std::thread::sleep(std::time::Duration::from_millis(50));
        let (status, body) = h.send(call("POST", "/v1/seqgen", "/v1/seqgen", ana).json(&design));
        let _ = first.join();
        if status == 429 {
            refused = Some(serde_json::from_str::<Value>(&body).unwrap()["field"].clone());
            break;
        }
    }
    assert_eq!(refused, Some(json!("max_designs_per_user")));

    // The lab, once and as events; the usage per owner for admins.
    let (_, lab) = h.send(call("GET", "/v1/lab", "/v1/lab", ana));
    assert_eq!(serde_json::from_str::<Value>(&lab).unwrap()["service"]["service"], json!("s2-sim"));
    let (_, event) = h.send(call("GET", "/v1/lab/events", "/v1/lab/events", ana).first_event());
    assert!(event.starts_with("event: lab\ndata: {"), "{event}");
    let (_, usage) = h.send(call("GET", "/v1/admin/usage", "/v1/admin/usage", root));
    assert!(serde_json::from_str::<Value>(&usage).unwrap().is_array(), "{usage}");
    assert_eq!(h.send(call("GET", "/v1/admin/usage", "/v1/admin/usage", ana)).0, 403);
    let (_, pinned) = h.send(call("PUT", "/v1/jobs/{id}/pin", format!("/v1/jobs/{id}/pin"), ana));
    assert_eq!(serde_json::from_str::<Value>(&pinned).unwrap()["pinned"], json!(true));
    h.send(call("DELETE", "/v1/jobs/{id}/pin", format!("/v1/jobs/{id}/pin"), ana));
    assert_eq!(h.send(call("DELETE", "/v1/jobs/{id}", format!("/v1/jobs/{id}"), ana)).0, 409);
    assert_eq!(
        h.send(
            call("POST", "/v1/jobs/{id}/input", format!("/v1/jobs/{id}/input"), ana)
                .json(&json!({"seq": 0, "input": "keep_alive"}))
        )
        .0,
        409
    );
    let postcard: s2_proto::service::Submission = codec::from_json(&submission("sim").to_string()).unwrap();
    let postcard =
        call("POST", "/v1/jobs", "/v1/jobs", ana).bytes("application/x-postcard", codec::to_postcard(&postcard));
    assert_eq!(h.send(postcard).0, 201);

    // Unknown jobs, for every route that names one.
    for (method, route) in [
        ("GET", "/v1/jobs/{id}"),
        ("DELETE", "/v1/jobs/{id}"),
        ("GET", "/v1/jobs/{id}/spikes"),
        ("GET", "/v1/jobs/{id}/result"),
        ("PUT", "/v1/jobs/{id}/pin"),
        ("DELETE", "/v1/jobs/{id}/pin"),
        ("GET", "/v1/jobs/{id}/spec"),
        ("GET", "/v1/jobs/{id}/trajectory"),
    ] {
        assert_eq!(h.send(call(method, route, route.replace("{id}", "nope"), ana)).0, 404);
    }
    let keep_alive = json!({"seq": 0, "input": "keep_alive"});
    assert_eq!(h.send(call("POST", "/v1/jobs/{id}/input", "/v1/jobs/nope/input", ana).json(&keep_alive)).0, 404);

    // Refused submissions: a bad spec, a target the service lacks, an undecodable body, a quota,
    // a body too large.
    let mut bad = submission("sim");
    bad["job"]["network"]["populations"][0]["size"] = json!(0);
    let (status, body) = h.send(call("POST", "/v1/jobs", "/v1/jobs", ana).json(&bad));
    assert_eq!((status, serde_json::from_str::<Value>(&body).unwrap()["code"].clone()), (400, json!("invalid_job")));
    assert_eq!(h.send(call("POST", "/v1/jobs", "/v1/jobs", ana).json(&submission("board"))).0, 400);
    assert_eq!(h.send(call("POST", "/v1/jobs", "/v1/jobs", ana).bytes("application/json", b"{".to_vec())).0, 400);
    let mut urgent = submission("sim");
    urgent["priority"] = json!(1000);
    let (status, body) = h.send(call("POST", "/v1/jobs", "/v1/jobs", ana).json(&urgent));
    assert_eq!((status, serde_json::from_str::<Value>(&body).unwrap()["field"].clone()), (403, json!("priority")));
    let mut long = submission("sim");
    long["job"]["run"]["steps"] = json!(5000);
    assert_eq!(h.send(call("POST", "/v1/jobs", "/v1/jobs", ana).json(&long)).0, 429);
    let huge = vec![b' '; s2_core::http::MAX_BODY + 1];
    assert_eq!(h.send(call("POST", "/v1/jobs", "/v1/jobs", ana).bytes("application/json", huge)).0, 413);
    // An idempotency key: the same submission again is its job; another job with it, a conflict.
    let mut keyed = submission("sim");
    keyed["idempotency_key"] = json!("key-1");
    let (_, first) = h.send(call("POST", "/v1/jobs", "/v1/jobs", ana).json(&keyed));
    let (_, again) = h.send(call("POST", "/v1/jobs", "/v1/jobs", ana).json(&keyed));
    let id_of = |body: &str| serde_json::from_str::<Value>(body).unwrap()["id"].clone();
    assert_eq!(id_of(&first), id_of(&again));
    keyed["job"]["run"]["steps"] = json!(7);
    let (status, body) = h.send(call("POST", "/v1/jobs", "/v1/jobs", ana).json(&keyed));
    assert_eq!(
        (status, serde_json::from_str::<Value>(&body).unwrap()["field"].clone()),
        (409, json!("idempotency_key"))
    );

    // A session: opened, run in, listed, read and closed; the refusals of each.
    let open = |body: Value| call("POST", "/v1/sessions", "/v1/sessions", ana).json(&body);
    let field_of = |body: &str| serde_json::from_str::<Value>(body).unwrap()["field"].clone();
    let (status, body) = h.send(open(json!({"target": "sim", "idle_ms": 60000})));
    assert_eq!(status, 201, "{body}");
    let session = serde_json::from_str::<Value>(&body).unwrap()["id"].as_str().unwrap().to_string();
    let mut run = submission("sim");
    run["session"] = json!(session);
    let (status, body) = h.send(call("POST", "/v1/jobs", "/v1/jobs", ana).json(&run));
    assert_eq!(status, 201, "{body}");
    wait_until_completed(&mut h, serde_json::from_str::<Value>(&body).unwrap()["id"].as_str().unwrap());
    run["session"] = json!("nobody");
    let (status, body) = h.send(call("POST", "/v1/jobs", "/v1/jobs", ana).json(&run));
    assert_eq!((status, field_of(&body)), (404, json!("session")), "{body}");
    h.send(call("GET", "/v1/sessions", "/v1/sessions?closed=true", ana));
    assert_eq!(h.send(call("GET", "/v1/sessions", "/v1/sessions?closed=maybe", ana)).0, 400);
    let (_, body) = h.send(call("GET", "/v1/sessions/{id}", format!("/v1/sessions/{session}"), ana));
    assert_eq!(serde_json::from_str::<Value>(&body).unwrap()["runs"], json!(1), "{body}");
    assert_eq!(h.send(call("GET", "/v1/sessions/{id}", "/v1/sessions/nobody", ana)).0, 404);
    assert_eq!(h.send(call("DELETE", "/v1/sessions/{id}", "/v1/sessions/nobody", ana)).0, 404);
    let (status, body) = h.send(open(json!({"target": "sim", "limit_ms": 10})));
    assert_eq!((status, field_of(&body)), (400, json!("limit_ms")), "{body}");
    let (status, body) = h.send(open(json!({"target": "sim", "priority": 1000})));
    assert_eq!((status, field_of(&body)), (403, json!("priority")), "{body}");
    let huge = vec![b' '; s2_core::http::MAX_BODY + 1];
    assert_eq!(h.send(call("POST", "/v1/sessions", "/v1/sessions", ana).bytes("application/json", huge)).0, 413);
    let (_, body) = h.send(open(json!({"target": "sim"})));
    let second = serde_json::from_str::<Value>(&body).unwrap()["id"].as_str().unwrap().to_string();
    let (status, body) = h.send(open(json!({"target": "sim"})));
    assert_eq!((status, field_of(&body)), (429, json!("max_sessions_per_user")), "{body}");
    for id in [&session, &second] {
        assert_eq!(h.send(call("DELETE", "/v1/sessions/{id}", format!("/v1/sessions/{id}"), ana)).0, 200);
    }

    // A job mapped without running it: onto a board named (this service has none), refused
    // without one, for an unknown one, for a bad job, a body too large, and a job that does not
    // fit, naming the population that does not.
    let map =
        |board: Value, job: &Value| call("POST", "/v1/map", "/v1/map", ana).json(&json!({"board": board, "job": job}));
    let (status, body) = h.send(map(json!("1"), &job));
    let report: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(
        (status, &report["board"], &report["pes"], &report["populations"][0]["name"]),
        (200, &json!("1"), &json!(6), &json!("wta")),
        "{body}"
    );
    let (status, body) = h.send(map(Value::Null, &job));
    assert_eq!(
        (status, serde_json::from_str::<Value>(&body).unwrap()["field"].clone()),
        (400, json!("board")),
        "{body}"
    );
    assert_eq!(h.send(map(json!("3x3"), &job)).0, 400);
    assert_eq!(h.send(map(json!("1"), &bad["job"])).0, 400);
    let huge = vec![b' '; s2_core::http::MAX_BODY + 1];
    assert_eq!(h.send(call("POST", "/v1/map", "/v1/map", ana).bytes("application/json", huge)).0, 413);
    let mut wide = job.clone();
    let big = json!({"name": "big", "size": 150, "model": "lif", "params": {"theta": 1.0}, "record": {"spikes": true}});
    wide["network"]["populations"].as_array_mut().unwrap().push(big);
    wide["placement"] = json!([{"population": "big", "max_neurons_per_pe": 1}]);
    let (status, body) = h.send(map(json!("1"), &wide));
    let refusal: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(
        (status, &refusal["code"], &refusal["field"]),
        (422, &json!("does_not_fit"), &json!("job.network.populations[2]")),
        "{body}"
    );
    assert!(refusal["message"].as_str().unwrap().contains("population big does not fit"), "{body}");
    let (status, body) = h.send(map(json!("2x2"), &wide));
    let report: Value = serde_json::from_str(&body).unwrap();
    assert_eq!((status, &report["chips"], &report["populations"][2]["pes"]), (200, &json!(2), &json!(150)), "{body}");
    // One mapping of a user's at a time: a second, while a large one maps, is refused.
    let mut large = job.clone();
    let big = json!({"name": "big", "size": 1_000_000, "model": "lif", "params": {"theta": 1.0}});
    large["network"]["populations"].as_array_mut().unwrap().push(big);
    let chain = json!({"pre": "big", "post": "big", "receptor": "exc", "connector": {"one_to_one": {"weight": 1}}});
    large["network"]["projections"].as_array_mut().unwrap().push(chain);
    let slow = json!({"board": "48", "job": large}).to_string();
    let mut refused = None;
    for _ in 0..20 {
        let (url, slow) = (format!("{}/v1/map", h.url), slow.clone());
        let first =
            std::thread::spawn(move || ureq::post(&url).set("authorization", "Bearer ana").send_string(&slow).is_ok());
        std::thread::sleep(std::time::Duration::from_millis(50));
        let (status, body) = h.send(map(json!("1"), &job));
        let _ = first.join();
        if status == 429 {
            refused = Some(serde_json::from_str::<Value>(&body).unwrap()["field"].clone());
            break;
        }
    }
    assert_eq!(refused, Some(json!("max_maps_per_user")));

    // The operator's controls; a user may not use them.
    h.send(call("GET", "/v1/board", "/v1/board", ana));
    h.send(call("GET", "/v1/admin", "/v1/admin", root));
    assert_eq!(h.send(call("GET", "/v1/admin", "/v1/admin", ana)).0, 403);
    assert_eq!(h.send(call("POST", "/v1/admin/{action}", "/v1/admin/drain", ana)).0, 403);
    assert_eq!(h.send(call("POST", "/v1/admin/{action}", "/v1/admin/bogus", root)).0, 404);
    h.send(call("POST", "/v1/admin/{action}", "/v1/admin/drain", root));
    assert_eq!(h.send(call("POST", "/v1/jobs", "/v1/jobs", ana).json(&submission("sim"))).0, 503);
    let opening = call("POST", "/v1/sessions", "/v1/sessions", ana).json(&json!({"target": "sim"}));
    assert_eq!(h.send(opening).0, 503);
    h.send(call("POST", "/v1/admin/{action}", "/v1/admin/resume", root));

    // While the queue is paused: a queued job has no result, takes live input, and is cancelled.
    h.send(call("POST", "/v1/admin/{action}", "/v1/admin/pause", root));
    let mut live = submission("sim");
    live["live"] = json!({});
    let (_, body) = h.send(call("POST", "/v1/jobs", "/v1/jobs", ana).json(&live));
    let queued = serde_json::from_str::<Value>(&body).unwrap()["id"].as_str().unwrap().to_string();
    assert_eq!(h.send(call("GET", "/v1/jobs/{id}/result", format!("/v1/jobs/{queued}/result"), ana)).0, 409);
    let trajectory = call("GET", "/v1/jobs/{id}/trajectory", format!("/v1/jobs/{queued}/trajectory"), ana);
    assert_eq!(h.send(trajectory).0, 409);
    let input = format!("/v1/jobs/{queued}/input");
    assert_eq!(h.send(call("POST", "/v1/jobs/{id}/input", input.clone(), ana).json(&keep_alive)).0, 202);
    let not_a_message = call("POST", "/v1/jobs/{id}/input", input.clone(), ana).json(&json!({"seq": "x"}));
    assert_eq!(h.send(not_a_message).0, 400);
    let huge = vec![b' '; s2_core::http::MAX_INPUT_BODY + 1];
    assert_eq!(h.send(call("POST", "/v1/jobs/{id}/input", input, ana).bytes("application/json", huge)).0, 413);
    assert_eq!(h.send(call("DELETE", "/v1/jobs/{id}", format!("/v1/jobs/{queued}"), ana)).0, 200);
    h.send(call("POST", "/v1/admin/{action}", "/v1/admin/resume", root));

    let unmet = h.unmet();
    assert!(unmet.is_empty(), "documented answers no request met: {unmet:?}");
    service.stop();
    let _ = std::fs::remove_dir_all(&data);
}
