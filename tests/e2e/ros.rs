//! The ROS 2 bridge behind the lab's router and its access control (`deploy/`): the robot's own
//! ROS 2 nodes hear the job its bridge holds and steer it; another user's ROS 2 node on the same
//! zenoh network sees the bridge in the ROS 2 graph but neither hears nor steers it. The release
//! binaries, over loopback (TLS with mutual certificates).

use s2_e2e::lab_router::LabRouter;
use s2_e2e::{binary, scratch, Running};
use s2_ros::graph::{attachment, NodeName};
use s2_ros::msgs::{from_payload, to_payload, Float32, PolarState, StringMessage, FLOAT32, POLAR_STATE, STRING};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

const DOMAIN: u32 = 7;

/// The statuses and polar states a session hears of the bridge.
#[derive(Default)]
struct Heard {
    statuses: Vec<serde_json::Value>,
    states: usize,
}

fn listen(session: &zenoh::Session, bridge: &NodeName) -> (Arc<Mutex<Heard>>, Vec<zenoh::pubsub::Subscriber<()>>) {
    let heard = Arc::new(Mutex::new(Heard::default()));
    let (statuses, states) = (heard.clone(), heard.clone());
    let status = session
        .declare_subscriber(bridge.data_key(&bridge.resolve("~/status"), &STRING))
        .callback(move |sample| {
            let text = from_payload::<StringMessage>(&sample.payload().to_bytes()).unwrap().data;
            statuses.lock().unwrap().statuses.push(serde_json::from_str(&text).unwrap());
        })
        .wait()
        .unwrap();
    let polar = session
        .declare_subscriber(bridge.data_key(&bridge.resolve("~/polar_state"), &POLAR_STATE))
        .callback(move |sample| {
            from_payload::<PolarState>(&sample.payload().to_bytes()).unwrap();
            states.lock().unwrap().states += 1;
        })
        .wait()
        .unwrap();
    (heard, vec![status, polar])
}

/// The inputs the job applied, by the last status heard.
fn applied(heard: &Mutex<Heard>) -> u64 {
    heard.lock().unwrap().statuses.last().map_or(0, |s| s["live"]["inputs_applied"].as_u64().unwrap_or(0))
}

/// Publish a wanted dwell on the bridge's `~/speed` from `session`, as a ROS 2 publisher does.
fn publish_speed(session: &zenoh::Session, bridge: &NodeName, dwell: f32) {
    let key = bridge.data_key(&bridge.resolve("~/speed"), &FLOAT32);
    let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos() as i64;
    session.put(key, to_payload(&Float32 { data: dwell })).attachment(attachment(1, now, &[9; 16])).wait().unwrap();
}

#[test]
fn through_the_lab_router_only_the_robots_ros_2_nodes_hear_and_steer_its_bridge() {
    let dir = scratch("ros_acl");
    let router = LabRouter::start(&dir, true);
    let (_sim, _, robot_token) = router.service();
    let robot_file = router.session_file("arm-robot");
    let _bridge = Running(
        std::process::Command::new(binary("s2-ros"))
            .args(["--zenoh", &router.endpoint, "--zenoh-config", robot_file.to_str().unwrap()])
            .args(["--prefix", "s2/sim", "--token", &robot_token, "--nodes", "16", "--steps", "60000"])
            .args(["--domain", &DOMAIN.to_string(), "--namespace", "/arm_robot"])
            .stdout(std::process::Stdio::null())
            .stderr(std::fs::File::create(dir.join("bridge.err")).unwrap())
            .spawn()
            .expect("start s2-ros"),
    );
    let open = |name: &str| zenoh::open(zenoh::Config::from_file(router.session_file(name)).unwrap()).wait().unwrap();
    let (robot, ada) = (open("arm-robot"), open("ada"));
    let bridge = NodeName::new(DOMAIN, "/arm_robot", "s2gate", "0").unwrap();
    // Both see the bridge in the ROS 2 graph.
    let graph = |session: &zenoh::Session| -> Vec<String> {
        let replies = session.liveliness().get(format!("@ros2_lv/{DOMAIN}/**")).timeout(Duration::from_secs(1)).wait();
        let mut keys = Vec::new();
        while let Ok(reply) = replies.as_ref().unwrap().recv() {
            keys.extend(reply.result().ok().map(|s| s.key_expr().to_string()));
        }
        keys
    };
    let started = Instant::now();
    while graph(&robot).iter().filter(|k| k.contains("/%arm_robot/s2gate")).count() < 9 {
        assert!(started.elapsed() < Duration::from_secs(30), "the bridge never appeared: {:?}", graph(&robot));
        std::thread::sleep(Duration::from_millis(200));
    }
    assert!(graph(&ada).iter().any(|k| k.contains("/NN/%/%arm_robot/s2gate")), "ada sees the node");

    let (robot_heard, _robot_subscribers) = listen(&robot, &bridge);
    let (ada_heard, _ada_subscribers) = listen(&ada, &bridge);
    std::thread::sleep(Duration::from_millis(1500));
    assert!(robot_heard.lock().unwrap().states > 500, "the robot hears the polar state");
    assert_eq!(applied(&robot_heard), 0);
    // ada's node publishes a speed: the router drops it, the job never sees it.
    publish_speed(&ada, &bridge, 55.0);
    std::thread::sleep(Duration::from_millis(1500));
    assert_eq!(applied(&robot_heard), 0, "another user's node steered the job");
    // The robot's does. It publishes again every half second, as a robot's controller does: a
    // put is best effort, and one the loaded router dropped would otherwise end the test.
    let steered = Instant::now();
    let mut published = 0;
    while applied(&robot_heard) == 0 {
        if steered.elapsed() >= Duration::from_millis(500 * published) {
            publish_speed(&robot, &bridge, 55.0);
            published += 1;
        }
        if steered.elapsed() > Duration::from_secs(10) {
            let heard = robot_heard.lock().unwrap();
            panic!(
                "the robot's speed was never applied: {} statuses heard, the last {:?}; the bridge's log:\n{}",
                heard.statuses.len(),
                heard.statuses.last(),
                std::fs::read_to_string(dir.join("bridge.err")).unwrap_or_default()
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let ada_heard = ada_heard.lock().unwrap();
    assert_eq!((ada_heard.states, ada_heard.statuses.len()), (0, 0), "another user heard the robot's topics");
}

#[test]
fn the_example_robot_as_a_ros_2_node_steers_the_bridges_job_and_its_arm_follows() {
    let dir = scratch("ros_arm");
    let router = LabRouter::start(&dir, false);
    let (_sim, sim) = s2_e2e::start_service("s2-sim", &dir.join("sim"), &["--zenoh-connect", &router.endpoint]);
    let _bridge = Running(
        std::process::Command::new(binary("s2-ros"))
            .args(["--zenoh", &router.endpoint, "--token", &sim.token, "--nodes", "16", "--steps", "100000"])
            .stdout(std::process::Stdio::null())
            .spawn()
            .expect("start s2-ros"),
    );
    let out = s2_e2e::run(std::process::Command::new(binary("s2-arm")).args([
        "--ros",
        "--zenoh",
        &router.endpoint,
        "--bridge",
        "/s2gate",
        "--ticks",
        "3000",
    ]));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("reverse (at 30 % of the run)") && stdout.contains("smaller radius"), "{stdout}");
    let done = stdout.lines().find(|l| l.starts_with("done:")).unwrap();
    let handovers = done.split(", ").find_map(|part| part.strip_prefix("handovers ")).unwrap();
    let (up, down) = handovers.split_once(" / ").unwrap();
    let count = |text: &str| text.split(' ').next().unwrap().parse::<u32>().unwrap();
    assert!(count(up) >= 5 && count(down) >= 5, "the robot's reverse reached the job: {done}");
}
