//! A planar arm of two links: inverse kinematics for the hand's goal and joints that turn at a
//! bounded speed, so the hand lags a fast trajectory as a real arm would.

/// Link lengths (reach 1).
const L1: f64 = 0.5;
const L2: f64 = 0.5;
/// Largest joint turn per control step (one polar state, normally one tick): 12 rad/s at 1 ms.
const MAX_TURN: f64 = 0.012;

/// The hand's goal for a polar state: radius r ∈ [0, 1] maps into the reachable ring [0.1, 0.9].
pub(crate) fn target(phi: f64, r: f64) -> (f64, f64) {
    let rho = 0.1 + 0.8 * r.clamp(0.0, 1.0);
    (rho * phi.cos(), rho * phi.sin())
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Arm {
    /// Shoulder and elbow angles, radians.
    pub q: (f64, f64),
}

impl Default for Arm {
    fn default() -> Self {
        Arm { q: (0.0, std::f64::consts::FRAC_PI_2) }
    }
}

/// Joint angles that put the hand at `(x, y)` (elbow up), clamped to the reachable ring.
pub(crate) fn inverse(x: f64, y: f64) -> (f64, f64) {
    let d2 = (x * x + y * y).clamp(((L1 - L2) * (L1 - L2)).max(1e-9), (L1 + L2) * (L1 + L2));
    let q2 = ((d2 - L1 * L1 - L2 * L2) / (2.0 * L1 * L2)).clamp(-1.0, 1.0).acos();
    let q1 = y.atan2(x) - (L2 * q2.sin()).atan2(L1 + L2 * q2.cos());
    (q1, q2)
}

/// Where the hand is for joint angles `q`.
pub(crate) fn forward(q: (f64, f64)) -> (f64, f64) {
    (L1 * q.0.cos() + L2 * (q.0 + q.1).cos(), L1 * q.0.sin() + L2 * (q.0 + q.1).sin())
}

/// The shortest signed turn from `a` to `b`.
fn turn(a: f64, b: f64) -> f64 {
    (b - a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

impl Arm {
    /// Turn the joints towards the goal by at most [`MAX_TURN`]; returns the hand's position.
    pub(crate) fn follow(&mut self, goal: (f64, f64)) -> (f64, f64) {
        let wanted = inverse(goal.0, goal.1);
        let wrap = |q: f64| turn(0.0, q);
        self.q.0 = wrap(self.q.0 + turn(self.q.0, wanted.0).clamp(-MAX_TURN, MAX_TURN));
        self.q.1 = wrap(self.q.1 + turn(self.q.1, wanted.1).clamp(-MAX_TURN, MAX_TURN));
        forward(self.q)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_kinematics_reaches_the_goal() {
        for (phi, r) in [(0.0, 0.0), (1.0, 0.5), (3.0, 1.0), (5.5, 0.2)] {
            let goal = target(phi, r);
            let hand = forward(inverse(goal.0, goal.1));
            assert!((hand.0 - goal.0).abs() < 1e-9 && (hand.1 - goal.1).abs() < 1e-9, "{goal:?} → {hand:?}");
        }
    }

    #[test]
    fn joints_turn_at_a_bounded_speed_and_converge() {
        let mut arm = Arm::default();
        let goal = target(2.0, 0.7);
        let first = arm;
        arm.follow(goal);
        assert!((arm.q.0 - first.q.0).abs() <= MAX_TURN + 1e-12);
        for _ in 0..2000 {
            arm.follow(goal);
        }
        let hand = forward(arm.q);
        assert!((hand.0 - goal.0).hypot(hand.1 - goal.1) < 1e-6);
    }
}
