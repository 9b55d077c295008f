//! Jobs per second across a lab of 1, 2 and 4 emulated boards sharing one PostgreSQL store:
//! 200 N = 16 sequence generators of 2000 steps from 10 users, queued before the services
//! start, timed until the last one completes. Each board is its own gateway service (in this
//! process) with its own emulated chip; packing is on. Twice: with the chips paced at a 100 µs
//! tick, as hardware runs (a chip run lasts its steps × the tick, so boards add up however few
//! host cores emulate them), and free-running, where the emulators share this host's cores.
//!
//! `cargo bench -p s2-core --bench lab` (starts its own PostgreSQL server, as the tests do)

use s2_core::auth::Identity;
use s2_core::runner::{BoardRunner, Runner};
use s2_core::service::{Service, Settings};
use s2_core::store::Store;
use s2_e2e::postgres::TestPostgres;
use s2_engine::seqgen::{design, SeqGenParams};
use s2_proto::service::{Submission, Target};
use std::sync::Arc;
use std::time::{Duration, Instant};

const JOBS: usize = 200;
const USERS: usize = 10;

/// Wall seconds from the services' start to the last job's end, and the jobs each board ran.
fn drain(postgres: &TestPostgres, boards: usize, tick: Option<Duration>) -> (f64, Vec<usize>) {
    let url = postgres.new_database();
    let emulators: Vec<_> = (0..boards)
        .map(|_| s2_board::server::spawn("127.0.0.1:0".parse().unwrap(), Default::default()).unwrap())
        .collect();
    let services: Vec<Arc<Service>> = emulators
        .iter()
        .enumerate()
        .map(|(k, emulator)| {
            let board = Arc::new(BoardRunner::new(emulator.addr(), s2_board::mapper::MapOptions::default(), tick));
            let runners: Vec<(Arc<dyn Runner>, Vec<Target>)> = vec![(board, vec![Target::Board])];
            let settings = Settings { lab_name: Some(format!("board-{k}")), ..Settings::default() };
            Service::with("s2-gateway", Store::connect(&url).unwrap(), runners, settings)
        })
        .collect();
    let job = design(&SeqGenParams::sized(16, 2000)).unwrap().job;
    let users: Vec<Identity> = (0..USERS).map(|u| Identity::user(&format!("user{u}"))).collect();
    let ids: Vec<(usize, String)> = (0..JOBS)
        .map(|k| {
            let user = k % USERS;
            (user, services[0].submit(&users[user], &Submission::new(Target::Board, job.clone())).unwrap().id)
        })
        .collect();
    let started = Instant::now();
    for service in &services {
        service.start().unwrap();
    }
    let mut ran = vec![0; boards];
    for (user, id) in &ids {
        let status = loop {
            let status = services[0].status(&users[*user], id).unwrap();
            if status.state.is_terminal() {
                break status;
            }
            std::thread::sleep(Duration::from_millis(2));
        };
        let by = status.ran_by.expect("a board took it");
        ran[by.trim_start_matches("board-").parse::<usize>().unwrap()] += 1;
    }
    let wall = started.elapsed().as_secs_f64();
    for service in &services {
        service.stop();
    }
    (wall, ran)
}

fn main() {
    let postgres = TestPostgres::start();
    println!("{JOBS} N = 16 sequence generators of 2000 steps from {USERS} users, boards sharing one PostgreSQL store");
    for (clock, tick) in [("paced, 100 µs tick", Some(Duration::from_micros(100))), ("free-running", None)] {
        println!("{clock}:");
        let mut one = None;
        for boards in [1, 2, 4] {
            let (wall, ran) = drain(&postgres, boards, tick);
            let rate = JOBS as f64 / wall;
            let base = *one.get_or_insert(rate);
            println!(
                "  {boards} board{}: {rate:>7.1} jobs/s  ({wall:.2} s; {:.2}x one board; jobs per board {ran:?})",
                if boards == 1 { " " } else { "s" },
                rate / base
            );
        }
    }
}
