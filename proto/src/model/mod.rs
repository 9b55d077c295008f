//! The neuron arithmetic of `proto/MODEL.md`, written once. Every engine (reference, fast, batch,
//! the board emulator) calls these functions; none re-derives the formulas.
//!
//! Rust never contracts `a * b + c` into a fused multiply-add and uses IEEE-754 binary32 with
//! round-to-nearest-even on every target we build for, so these expressions have one result.

use crate::job::{Model, Params, Receptor, Reset};

/// Number of slots of the delay ring: a delay `d` in `0..DELAY_SLOTS` arrives `d + 1` steps later.
pub const DELAY_SLOTS: usize = 8;
/// Largest delay a projection may have.
pub const MAX_DELAY: u32 = DELAY_SLOTS as u32 - 1;

/// Slot of the delay ring that a spike emitted at `step` with `delay` lands in.
#[inline(always)]
pub fn arrival_slot(step: u32, delay: u32) -> usize {
    (step.wrapping_add(1).wrapping_add(delay) as usize) % DELAY_SLOTS
}

/// Slot of the delay ring consumed at `step`.
#[inline(always)]
pub fn current_slot(step: u32) -> usize {
    step as usize % DELAY_SLOTS
}

/// The one NaN bit pattern of model state: the quiet NaN with sign 0 and payload 0.
pub const CANONICAL_NAN_BITS: u32 = 0x7FC0_0000;

/// The operations MODEL.md's arithmetic is made of, on one value (`f32`, with `bool` for truth
/// and `u32` counters) or on several neurons at once (an engine's vector of lanes, every
/// operation applied lane by lane). The formulas below are written once, over this trait, so an
/// engine that runs them on vectors does the very same IEEE operations in the same order.
pub trait Lanes: Copy {
    /// Per-lane truth.
    type Mask: Copy;
    /// Per-lane refractory counters.
    type Count: Copy + PartialEq + std::fmt::Debug;
    /// Per-lane exact integer input of one channel.
    type Input: Copy;
    /// Every lane `x`.
    fn splat(x: f32) -> Self;
    /// Every counter `n`.
    fn splat_count(n: u32) -> Self::Count;
    /// Every lane `truth`.
    fn splat_mask(truth: bool) -> Self::Mask;
    /// One binary32 addition per lane.
    fn add(self, other: Self) -> Self;
    /// One binary32 subtraction per lane.
    fn sub(self, other: Self) -> Self;
    /// One binary32 multiplication per lane.
    fn mul(self, other: Self) -> Self;
    /// `|x|` per lane (the sign bit cleared).
    fn abs(self) -> Self;
    /// `x < other` per lane (false where either is NaN).
    fn lt(self, other: Self) -> Self::Mask;
    /// `x >= other` per lane (false where either is NaN).
    fn ge(self, other: Self) -> Self::Mask;
    /// Whether each lane is a NaN.
    fn is_nan(self) -> Self::Mask;
    /// `float(I)`, rounded to nearest-even.
    fn from_input(input: Self::Input) -> Self;
    /// `then` where `mask`, else `otherwise`.
    fn select(mask: Self::Mask, then: Self, otherwise: Self) -> Self;
    /// `then` where `mask`, else `otherwise`, for counters.
    fn select_count(mask: Self::Mask, then: Self::Count, otherwise: Self::Count) -> Self::Count;
    /// `!mask & other`.
    fn and_not(mask: Self::Mask, other: Self::Mask) -> Self::Mask;
    /// `count > 0` per lane.
    fn is_positive(count: Self::Count) -> Self::Mask;
    /// `count - 1` per lane, wrapping (taken only where the count is positive).
    fn count_down(count: Self::Count) -> Self::Count;
    /// `mask` and, in each lane `i` where it holds, `keep(i)` (evaluated only there).
    fn and_each(mask: Self::Mask, keep: impl Fn(usize) -> bool) -> Self::Mask;
    /// `value(i)` in each lane `i`.
    fn from_each(value: impl Fn(usize) -> f32) -> Self;
}

impl Lanes for f32 {
    type Mask = bool;
    type Count = u32;
    type Input = i32;
    #[inline(always)]
    fn splat(x: f32) -> f32 {
        x
    }
    #[inline(always)]
    fn splat_count(n: u32) -> u32 {
        n
    }
    #[inline(always)]
    fn splat_mask(truth: bool) -> bool {
        truth
    }
    #[inline(always)]
    fn add(self, other: f32) -> f32 {
        self + other
    }
    #[inline(always)]
    fn sub(self, other: f32) -> f32 {
        self - other
    }
    #[inline(always)]
    fn mul(self, other: f32) -> f32 {
        self * other
    }
    #[inline(always)]
    fn abs(self) -> f32 {
        f32::abs(self)
    }
    #[inline(always)]
    fn lt(self, other: f32) -> bool {
        self < other
    }
    #[inline(always)]
    fn ge(self, other: f32) -> bool {
        self >= other
    }
    #[inline(always)]
    fn is_nan(self) -> bool {
        f32::is_nan(self)
    }
    #[inline(always)]
    fn from_input(input: i32) -> f32 {
        input as f32
    }
    #[inline(always)]
    fn select(mask: bool, then: f32, otherwise: f32) -> f32 {
        if mask {
            then
        } else {
            otherwise
        }
    }
    #[inline(always)]
    fn select_count(mask: bool, then: u32, otherwise: u32) -> u32 {
        if mask {
            then
        } else {
            otherwise
        }
    }
    #[inline(always)]
    fn and_not(mask: bool, other: bool) -> bool {
        !mask & other
    }
    #[inline(always)]
    fn is_positive(count: u32) -> bool {
        count > 0
    }
    #[inline(always)]
    fn count_down(count: u32) -> u32 {
        count.wrapping_sub(1)
    }
    #[inline(always)]
    fn and_each(mask: bool, keep: impl Fn(usize) -> bool) -> bool {
        mask && keep(0)
    }
    #[inline(always)]
    fn from_each(value: impl Fn(usize) -> f32) -> f32 {
        value(0)
    }
}

/// MODEL.md's flush: a subnormal (or zero) result becomes +0.0, a NaN becomes the canonical NaN.
/// Decaying traces and membranes would otherwise spend hundreds of steps in the subnormal range,
/// where x86 arithmetic is ~100× slower, for values far below any threshold. NaNs compare false,
/// so they never fire; x86 and Arm generate NaNs of opposite signs, so one pattern keeps
/// recorded voltages identical on both.
#[inline(always)]
pub fn flush_subnormal<L: Lanes>(x: L) -> L {
    // Both tests read x itself (a NaN is never tiny), so neither waits for the other.
    let tiny = x.abs().lt(L::splat(f32::MIN_POSITIVE));
    let nan = x.is_nan();
    L::select(nan, L::splat(f32::from_bits(CANONICAL_NAN_BITS)), L::select(tiny, L::splat(0.0), x))
}

/// Step 2 of MODEL.md: decay a synaptic trace, then add this step's exact integer input.
#[inline(always)]
pub fn decay_and_add<L: Lanes>(alpha: L, trace: L, input: L::Input) -> L {
    flush_subnormal(alpha.mul(trace).add(L::from_input(input)))
}

/// Step 3 of MODEL.md: the synaptic drive S from the three traces (unused channels are ignored).
/// `lif_cond`'s drive depends on the membrane too: [`conductance_drive`] computes it, and
/// `lif_alpha`'s on its rises: [`alpha_drive`]; for both this is +0.
#[inline(always)]
pub fn combine<L: Lanes>(model: Model, exc: L, inh: L, gain: L) -> L {
    flush_subnormal(match model {
        Model::Lif | Model::Alif | Model::Izhikevich | Model::LifProb | Model::QuboNeuron => exc.sub(inh),
        Model::LifGain => exc.mul(gain),
        Model::LifGated => exc.mul(gain).sub(inh),
        Model::SpikeSource | Model::LifCond | Model::LifAlpha => L::splat(0.0),
    })
}

mod currents;
mod definition;
mod draws;
mod neurons;
#[cfg(test)]
mod tests;

pub use currents::*;
pub use definition::*;
pub use draws::*;
pub use neurons::*;
