//! What the robot does with each polar state, whoever brings it (the service's zenoh API or a
//! ROS 2 bridge): the arm follows it, the timetable's commands fall due, handovers are counted,
//! every control step goes to the CSV, and progress is printed twice a second.

use crate::arm::{self, Arm};
use anyhow::{Context, Result};
use s2_proto::live::SeqGenControl;
use std::io::Write;
use std::time::Instant;

/// The robot following one run.
pub(crate) struct Follower {
    nodes: u32,
    ticks: u32,
    arm: Arm,
    commands: std::iter::Peekable<std::vec::IntoIter<(f64, &'static str, SeqGenControl)>>,
    csv: Option<std::fs::File>,
    /// Polar states seen.
    pub(crate) states: u64,
    error_sum: f64,
    last_node: Option<u32>,
    /// Each handover: +1 ascending, -1 descending (or the jump).
    moves: Vec<i64>,
    last_print: Instant,
    hand: (f64, f64),
}

impl Follower {
    /// A follower of a run of `ticks` on a ring of `nodes`, with its `timetable` (share of the
    /// run, name, command), writing every control step to `csv`.
    pub(crate) fn new(
        nodes: u32,
        ticks: u32,
        csv: Option<&std::path::Path>,
        timetable: Vec<(f64, &'static str, SeqGenControl)>,
    ) -> Result<Follower> {
        let csv = match csv {
            Some(path) => {
                let mut file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
                writeln!(file, "step,node,phi,r,target_x,target_y,q1,q2,x,y")?;
                Some(file)
            }
            None => None,
        };
        Ok(Follower {
            nodes,
            ticks,
            arm: Arm::default(),
            commands: timetable.into_iter().peekable(),
            csv,
            states: 0,
            error_sum: 0.0,
            last_node: None,
            moves: Vec::new(),
            last_print: Instant::now(),
            hand: (0.0, 0.0),
        })
    }

    /// The arm follows the state of `step`; the commands that fall due then.
    pub(crate) fn observe(&mut self, step: u32, node: u32, phi: f64, r: f64) -> Result<Vec<SeqGenControl>> {
        self.states += 1;
        let mut due = Vec::new();
        while let Some((share, what, control)) =
            self.commands.next_if(|(share, ..)| step as f64 >= share * self.ticks as f64)
        {
            println!("step {step:>6}: {what} (at {:.0} % of the run)", share * 100.0);
            due.push(control);
        }
        if self.last_node != Some(node) {
            if let Some(previous) = self.last_node {
                let n = self.nodes as i64;
                let jump = (node as i64 - previous as i64).rem_euclid(n);
                self.moves.push(if jump == n - 1 { -1 } else { jump });
            }
            self.last_node = Some(node);
        }
        let goal = arm::target(phi, r);
        self.hand = self.arm.follow(goal);
        self.error_sum += ((self.hand.0 - goal.0).powi(2) + (self.hand.1 - goal.1).powi(2)).sqrt();
        if let Some(file) = self.csv.as_mut() {
            let (q, hand) = (self.arm.q, self.hand);
            writeln!(
                file,
                "{step},{node},{phi:.5},{r:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
                goal.0, goal.1, q.0, q.1, hand.0, hand.1
            )?;
        }
        if self.last_print.elapsed().as_millis() > 500 {
            self.last_print = Instant::now();
            let (q, hand) = (self.arm.q, self.hand);
            println!(
                "step {step:>6}: node {node:>3}  phi {phi:5.2}  r {r:4.2}  joints ({:6.2}, {:6.2})  hand ({:5.2}, {:5.2})",
                q.0, q.1, hand.0, hand.1
            );
        }
        Ok(due)
    }

    /// Where the hand is.
    pub(crate) fn hand(&self) -> (f64, f64) {
        self.hand
    }

    /// The closing line: how the run ended (`state`, `why`), states, handovers each way and the
    /// mean tracking error.
    pub(crate) fn report(&self, state: &str, why: &str) {
        let forward = self.moves.iter().filter(|&&m| m == 1).count();
        let backward = self.moves.iter().filter(|&&m| m == -1).count();
        println!(
            "done: {state} ({why}), {} polar states, handovers {forward} ascending / {backward} descending, mean tracking error {:.3}",
            self.states,
            self.error_sum / self.states.max(1) as f64
        );
    }
}
