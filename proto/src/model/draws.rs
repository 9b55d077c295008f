//! The counter-based draws (MODEL.md §6): periodic firing, the Poisson draw and the normal
//! draw, each a function of (seed, neuron, step) alone, exact in integer and binary32.

/// Whether a periodic generator over `[start, stop)` fires at `step` for a neuron with `isi` and
/// `phase`. An ISI of 0 never fires.
#[inline]
pub fn periodic_fires(step: u32, start: u32, stop: u32, isi: u32, phase: u32) -> bool {
    let first = start as u64 + phase as u64;
    isi != 0 && step < stop && step as u64 >= first && (step as u64 - first).is_multiple_of(isi as u64)
}

/// The first step from `step` on at which [`periodic_fires`] holds, or `u32::MAX` if none does.
#[inline]
pub fn periodic_next(step: u32, start: u32, stop: u32, isi: u32, phase: u32) -> u32 {
    let first = start as u64 + phase as u64;
    if isi == 0 {
        return u32::MAX;
    }
    let (step, isi) = (step as u64, isi as u64);
    let next = if step <= first { first } else { first + (step - first).div_ceil(isi) * isi };
    if next < stop as u64 {
        next as u32
    } else {
        u32::MAX
    }
}

/// The 64-bit finaliser of SplitMix64 (Steele, Lea, Flood 2014), all arithmetic wrapping.
#[inline(always)]
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// A neuron's own stream of the counter-based draws, `mix(seed + γ·(neuron + 1))` (MODEL.md §6).
#[inline(always)]
fn neuron_stream(seed: u64, neuron: u32) -> u64 {
    mix64(seed.wrapping_add(GOLDEN_GAMMA.wrapping_mul(neuron as u64 + 1)))
}

/// The counter-based draw for Poisson sources: 32 uniform bits for (`seed`, `neuron`, `step`).
#[inline(always)]
pub fn poisson_draw(seed: u64, neuron: u32, step: u32) -> u32 {
    let per_neuron = neuron_stream(seed, neuron);
    (mix64(per_neuron.wrapping_add(GOLDEN_GAMMA.wrapping_mul(step as u64 + 1))) >> 32) as u32
}

/// The integer threshold of a `lif_prob` neuron's `firing_prob` (binary32, so exact in binary64).
#[inline]
pub fn firing_threshold(firing_prob: f32) -> u64 {
    poisson_threshold(firing_prob as f64)
}

/// The integer threshold a draw is compared against for spike probability `p` in [0, 1]:
/// `floor(p · 2^32)` evaluated in binary64, so p = 1 always fires and p = 0 never does.
#[inline]
pub fn poisson_threshold(p: f64) -> u64 {
    (p * 4_294_967_296.0).floor() as u64
}

/// Whether a `poisson_refractory` source neuron fires at `step`, `ready` being the first step at
/// which its dead time lets it (0 before its first spike; kept by the caller, one per neuron
/// and generator): it fires iff `step ≥ ready` and its draw says so, and then
/// `ready = step + 1 + refractory` (saturating: a step past the last one never comes).
#[inline(always)]
pub fn poisson_fires_after(
    seed: u64,
    neuron: u32,
    step: u32,
    threshold: u64,
    refractory: u32,
    ready: &mut u32,
) -> bool {
    let fires = step >= *ready && poisson_fires(seed, neuron, step, threshold);
    if fires {
        *ready = step.saturating_add(1).saturating_add(refractory);
    }
    fires
}

/// Whether a Poisson source with threshold `threshold` fires.
#[inline(always)]
pub fn poisson_fires(seed: u64, neuron: u32, step: u32, threshold: u64) -> bool {
    (poisson_draw(seed, neuron, step) as u64) < threshold
}

/// The mean of the sum of twelve uniform 16-bit integers, `12 · 65535 / 2`.
const TWELVE_UNIFORMS_MEAN: i32 = 393_210;

/// The counter-based standard normal draw for (`seed`, `neuron`, `step`), exact in integer and
/// binary32 arithmetic (MODEL.md §6): three 64-bit words `w_k = mix64(n ⊞ γ·(3·step + k + 1))`,
/// `n = mix64(seed ⊞ γ·(neuron + 1))`, cut into twelve 16-bit uniforms whose sum less its mean
/// (Irwin–Hall: mean 0, variance 1 − 2⁻³², within ±6) is scaled by 2⁻¹⁶. Both the conversion
/// (|sum| < 2²⁴) and the scaling are exact.
#[inline(always)]
pub fn normal_draw(seed: u64, neuron: u32, step: u32) -> f32 {
    let per_neuron = neuron_stream(seed, neuron);
    let mut sum = -TWELVE_UNIFORMS_MEAN;
    for k in 0..3u64 {
        let word = mix64(per_neuron.wrapping_add(GOLDEN_GAMMA.wrapping_mul(3 * step as u64 + k + 1)));
        sum += (0..4).map(|j| ((word >> (16 * j)) & 0xFFFF) as i32).sum::<i32>();
    }
    sum as f32 * (1.0 / 65536.0)
}
