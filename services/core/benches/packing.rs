//! Jobs per second on the board for a queue of many small jobs from many users, with and
//! without packing several into one chip run: 100 N = 16 sequence generators of 2000 steps
//! from 10 users, submitted before the workers start, timed until the last one completes.
//! Twice: with the chip paced at a 100 µs tick, as hardware runs (its PEs work in parallel, so
//! a chip run lasts its steps × the tick however many PEs it uses), and free-running, where the
//! emulator computes every PE in turn on one host core and packing saves only the overheads.
//!
//! `cargo bench -p s2-core --bench packing`

use s2_core::auth::Identity;
use s2_core::runner::{BoardRunner, Runner};
use s2_core::service::Service;
use s2_core::store::Store;
use s2_engine::seqgen::{design, SeqGenParams};
use s2_proto::service::{Submission, Target};
use std::sync::Arc;
use std::time::{Duration, Instant};

const JOBS: usize = 100;
const USERS: usize = 10;

/// Wall seconds from the workers' start to the last job's end, and the chip runs it took.
fn drain(packing: bool, tick: Option<Duration>) -> (f64, u64) {
    let emulator = s2_board::server::spawn("127.0.0.1:0".parse().unwrap(), Default::default()).unwrap();
    let mut board = BoardRunner::new(emulator.addr(), s2_board::mapper::MapOptions::default(), tick);
    board.packing = packing;
    let board = Arc::new(board);
    let runners: Vec<(Arc<dyn Runner>, Vec<Target>)> = vec![(board.clone(), vec![Target::Board])];
    let service = Service::new("bench", Store::open(std::path::Path::new(":memory:")).unwrap(), runners);
    let job = design(&SeqGenParams::sized(16, 2000)).unwrap().job;
    let users: Vec<Identity> = (0..USERS).map(|u| Identity::user(&format!("user{u}"))).collect();
    let ids: Vec<(usize, String)> = (0..JOBS)
        .map(|k| {
            (k % USERS, service.submit(&users[k % USERS], &Submission::new(Target::Board, job.clone())).unwrap().id)
        })
        .collect();
    let started = Instant::now();
    service.start().unwrap();
    for (user, id) in &ids {
        while !service.status(&users[*user], id).unwrap().state.is_terminal() {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let wall = started.elapsed().as_secs_f64();
    service.stop();
    (wall, board.chip_runs())
}

fn main() {
    println!("{JOBS} N = 16 sequence generators of 2000 steps from {USERS} users, one emulated board");
    for (clock, tick) in [("paced, 100 µs tick", Some(Duration::from_micros(100))), ("free-running", None)] {
        let (alone, alone_runs) = drain(false, tick);
        let (packed, packed_runs) = drain(true, tick);
        println!("{clock}:");
        for (name, wall, runs) in [("one job per chip run", alone, alone_runs), ("packed", packed, packed_runs)] {
            println!("  {name:<21} {:>7.1} jobs/s  ({wall:.2} s, {runs} chip runs)", JOBS as f64 / wall);
        }
        println!("  packing: {:.1}x the jobs per second", alone / packed);
    }
}
