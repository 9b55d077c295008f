//! The PE program (`firmware/s2pe.c`), compiled natively by the build script, and the emulator's
//! side of its hardware layer (`firmware/hal.h`). A [`BootedPe`] is one PE's SRAM that the
//! program has checked; its tick, packet and host-message calls run the C code on that SRAM,
//! and what the program asks of the hardware (multicast sends, DRAM writes, live output) comes
//! back as a [`TickOutput`].
//!
//! [`PeTrace`] records what one PE saw and did in a run, so that the same events can be replayed
//! on the cross-compiled program (`m4`) and compared call for call.

use std::cell::RefCell;
use std::ffi::c_void;

mod ffi {
    extern "C" {
        pub(super) fn s2pe_boot(sram: *mut u8, sram_bytes: u32) -> i32;
        pub(super) fn s2pe_tick(sram: *mut u8);
        pub(super) fn s2pe_packet(sram: *mut u8, key: u32);
        pub(super) fn s2pe_inject(sram: *mut u8, neuron: u32);
        pub(super) fn s2pe_silence(sram: *mut u8, from: u32);
    }
}

/// Why the PE program refused to boot from an SRAM image (`enum s2pe_status` of `s2pe.h`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum BootError {
    /// The first word is not the image magic.
    #[error("not a PE image (bad magic)")]
    BadMagic,
    /// The header's version is not the program's.
    #[error("image version is not the PE program's")]
    BadVersion,
    /// The PE kind and model codes do not go together.
    #[error("unknown PE kind or model")]
    BadKind,
    /// More neurons than the 8-bit neuron index reaches.
    #[error("more than 256 neurons")]
    TooManyNeurons,
    /// A region is unaligned or ends past the SRAM.
    #[error("a region lies outside the SRAM")]
    RegionOutsideSram,
    /// The regions are not in header order, or overlap each other or the header.
    #[error("the regions overlap or are out of order")]
    RegionsOverlap,
    /// The timer or routing region is too short.
    #[error("the timer or routing region is truncated")]
    RegionTruncated,
    /// The parameter region's count does not match its neurons or its length.
    #[error("bad neuron parameters")]
    BadParams,
    /// A population-table entry has an unknown channel or row kind, or a ring of size 0.
    #[error("bad population-table entry")]
    BadTableEntry,
    /// A list entry's row index or rows run past the synapse rows, or name a neuron not on the PE.
    #[error("bad synapse row")]
    BadSynapseRow,
    /// A source program is truncated, unknown or has values for the wrong number of neurons.
    #[error("bad source program")]
    BadProgram,
    /// The recording region is truncated or names a neuron not on the PE.
    #[error("bad recording region")]
    BadRecording,
    /// The state region is shorter than the program's state.
    #[error("the state region is too small")]
    StateTooSmall,
    /// A neuron PE's current is truncated, of an unknown kind, reaches a neuron not on the PE,
    /// or draws its noise every 0 ticks.
    #[error("bad injected current")]
    BadCurrent,
    /// A status code the program does not define.
    #[error("unknown boot status {0}")]
    Unknown(i32),
}

impl BootError {
    /// The meaning of a status code of `s2pe.h` (also as the Cortex-M4F harness reports it).
    pub fn check(status: i32) -> Result<(), BootError> {
        Err(match status {
            0 => return Ok(()),
            1 => BootError::BadMagic,
            2 => BootError::BadVersion,
            3 => BootError::BadKind,
            4 => BootError::TooManyNeurons,
            5 => BootError::RegionOutsideSram,
            6 => BootError::RegionTruncated,
            7 => BootError::BadParams,
            8 => BootError::BadTableEntry,
            9 => BootError::BadSynapseRow,
            10 => BootError::BadProgram,
            11 => BootError::BadRecording,
            12 => BootError::StateTooSmall,
            13 => BootError::RegionsOverlap,
            14 => BootError::BadCurrent,
            other => BootError::Unknown(other),
        })
    }
}

/// One DRAM write of the program: `len` bytes at `address`, the bytes at `start` of
/// [`TickOutput::dram_bytes`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DramWrite {
    /// Byte address in board DRAM.
    pub address: u64,
    /// Where the data starts in `dram_bytes`.
    pub start: usize,
    /// Bytes written.
    pub len: usize,
}

/// What the program asked of the hardware during one call, in call order.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TickOutput {
    /// Keys of the multicast packets sent, in order.
    pub spikes: Vec<u32>,
    /// DRAM writes, in order.
    pub dram: Vec<DramWrite>,
    /// The data of the DRAM writes, back to back.
    pub dram_bytes: Vec<u8>,
    /// The spike bitfield handed to the live stream (recording PEs), if any.
    pub live: Option<Vec<u32>>,
}

impl TickOutput {
    /// Forget the last call's output, keeping the allocations.
    pub fn clear(&mut self) {
        self.spikes.clear();
        self.dram.clear();
        self.dram_bytes.clear();
        self.live = None;
    }

    /// The bytes of one DRAM write.
    pub fn data(&self, write: &DramWrite) -> &[u8] {
        &self.dram_bytes[write.start..write.start + write.len]
    }

    /// The neurons of the live bitfield, in order (empty without one).
    pub fn live_neurons(&self) -> Vec<u8> {
        let Some(words) = &self.live else { return Vec::new() };
        (0..words.len() * 32).filter(|&i| words[i / 32] >> (i % 32) & 1 == 1).map(|i| i as u8).collect()
    }
}

thread_local! {
    /// The output of the PE program's call in progress on this thread.
    static SINK: RefCell<TickOutput> = RefCell::new(TickOutput::default());
}

#[no_mangle]
extern "C" fn hal_send_spike(key: u32) {
    SINK.with(|sink| sink.borrow_mut().spikes.push(key));
}

/// # Safety
/// `data` points to `bytes` readable bytes (the program passes its own state or stack).
#[no_mangle]
unsafe extern "C" fn hal_dram_write(address: u64, data: *const c_void, bytes: u32) {
    // SAFETY: the program passes a live buffer of `bytes` bytes, valid for the call.
    let data = unsafe { std::slice::from_raw_parts(data.cast::<u8>(), bytes as usize) };
    SINK.with(|sink| {
        let mut sink = sink.borrow_mut();
        let start = sink.dram_bytes.len();
        sink.dram_bytes.extend_from_slice(data);
        sink.dram.push(DramWrite { address, start, len: data.len() });
    });
}

/// # Safety
/// `bits` points to `words` readable u32 words.
#[no_mangle]
unsafe extern "C" fn hal_live_spikes(_key: u32, bits: *const u32, words: u32) {
    // SAFETY: the program passes its spike bitfield of `words` words, valid for the call.
    let bits = unsafe { std::slice::from_raw_parts(bits, words as usize) };
    SINK.with(|sink| sink.borrow_mut().live = Some(bits.to_vec()));
}

/// One PE's SRAM after the program has booted from it: every later call stays inside it.
pub struct BootedPe<'a> {
    sram: &'a mut [u32],
}

impl<'a> BootedPe<'a> {
    /// Boot the program from `sram` (the PE's data memory, word-aligned): it checks the image
    /// and sets the state of tick 0.
    pub fn boot(sram: &'a mut [u32]) -> Result<Self, BootError> {
        let bytes = u32::try_from(sram.len() * 4).expect("SRAM below 4 GiB");
        // SAFETY: the pointer and length describe `sram`, borrowed mutably for the call.
        let status = unsafe { ffi::s2pe_boot(sram.as_mut_ptr().cast(), bytes) };
        BootError::check(status)?;
        Ok(BootedPe { sram })
    }

    fn call(&mut self, out: &mut TickOutput, f: impl FnOnce(*mut u8)) {
        out.clear();
        SINK.with(|sink| std::mem::swap(&mut *sink.borrow_mut(), out));
        f(self.sram.as_mut_ptr().cast());
        SINK.with(|sink| std::mem::swap(&mut *sink.borrow_mut(), out));
    }

    /// Run the PE's next tick; `out` receives what it sent and recorded.
    pub fn tick(&mut self, out: &mut TickOutput) {
        // SAFETY: booted on this SRAM, which the borrow keeps from anyone else since; the
        // program checked at boot that its regions are disjoint (it writes only its state) and
        // that every offset a tick reads or writes lies inside them.
        self.call(out, |sram| unsafe { ffi::s2pe_tick(sram) });
    }

    /// A multicast packet with `key`, sent during the tick that just ran, arrives.
    pub fn packet(&mut self, key: u32) {
        // SAFETY: as for `tick`; a packet only adds to rings of neurons on the PE.
        unsafe { ffi::s2pe_packet(self.sram.as_mut_ptr().cast(), key) }
    }

    /// The host injects a spike of local source `neuron` at the coming tick.
    pub fn inject(&mut self, neuron: u32) {
        // SAFETY: as for `tick`; the program ignores neurons not on the PE.
        unsafe { ffi::s2pe_inject(self.sram.as_mut_ptr().cast(), neuron) }
    }

    /// The host silences this source PE's programs from tick `from` on.
    pub fn silence(&mut self, from: u32) {
        // SAFETY: as for `tick`.
        unsafe { ffi::s2pe_silence(self.sram.as_mut_ptr().cast(), from) }
    }
}

/// Something that happened to one PE during a run, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// A host injection of this local neuron for the coming tick.
    Inject(u32),
    /// A host silence of the PE's programs from this tick.
    Silence(u32),
    /// A timer tick.
    Tick,
    /// A received multicast packet with this key.
    Packet(u32),
}

impl Event {
    /// The event as two words: a tag (1 tick, 2 packet, 3 inject, 4 silence) and its argument.
    pub fn words(self) -> [u32; 2] {
        match self {
            Event::Tick => [1, 0],
            Event::Packet(key) => [2, key],
            Event::Inject(neuron) => [3, neuron],
            Event::Silence(from) => [4, from],
        }
    }
}

/// One PE's run: its SRAM at boot, every event it received, and what each tick made.
#[derive(Debug, Clone, PartialEq)]
pub struct PeTrace {
    /// The PE's index on the chip.
    pub pe: u16,
    /// The PE's data memory when the run started.
    pub sram: Vec<u32>,
    /// The events, in the order the PE received them.
    pub events: Vec<Event>,
    /// The output of each `Event::Tick`, in order.
    pub ticks: Vec<TickOutput>,
}

impl PeTrace {
    /// Replay the trace on the native program from its SRAM: the output of every tick, in order.
    pub fn replay(&self) -> Result<Vec<TickOutput>, BootError> {
        let mut sram = self.sram.clone();
        let mut pe = BootedPe::boot(&mut sram)?;
        let mut ticks = Vec::new();
        let mut out = TickOutput::default();
        for &event in &self.events {
            match event {
                Event::Inject(neuron) => pe.inject(neuron),
                Event::Silence(from) => pe.silence(from),
                Event::Tick => {
                    pe.tick(&mut out);
                    ticks.push(out.clone());
                }
                Event::Packet(key) => pe.packet(key),
            }
        }
        Ok(ticks)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chip::SRAM_BYTES_PER_PE;
    use crate::image;
    use crate::mapper::{map, MapOptions, StimulusMode};
    use proptest::prelude::*;
    use s2_engine::testgen::{jobs, Shape};

    const CANARY: u32 = 0xDEAD_BEEF;
    const WORDS: usize = SRAM_BYTES_PER_PE / 4;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

        /// Hostile SRAM: an image with bytes changed anywhere is refused at boot, or runs
        /// without writing past the PE's SRAM (a guard after it keeps its canary).
        #[test]
        fn a_corrupted_image_is_refused_or_runs_inside_its_sram(
            job in jobs(Shape { max_populations: 4, max_size: 30, max_projections: 5, max_steps: 20 }),
            stored in any::<bool>(),
            flips in proptest::collection::vec((any::<usize>(), 1..=255u8), 1..6),
            header_flips in proptest::collection::vec((12..84usize, 1..=255u8), 0..3),
            keys in proptest::collection::vec(any::<u32>(), 0..24),
        ) {
            let job = s2_proto::validate(&job, &s2_proto::Limits::default()).unwrap();
            let stimulus = if stored { StimulusMode::Stored } else { StimulusMode::Procedural };
            let mapping = map(&job, &MapOptions { stimulus, ..MapOptions::default() }).unwrap();
            for image in &mapping.images {
                let bytes = image::encode(image);
                let mut memory = vec![CANARY; WORDS + 4096];
                {
                    let sram: &mut [u8] = bytemuck::cast_slice_mut(&mut memory[..WORDS]);
                    sram[..bytes.len()].copy_from_slice(&bytes);
                    let intact = BootedPe::boot(bytemuck::cast_slice_mut(sram)).err();
                    prop_assert!(intact.is_none(), "an intact image boots: {intact:?}");
                    sram[..bytes.len()].copy_from_slice(&bytes);
                    // Anywhere, and in the region table in particular (offsets, lengths).
                    for &(at, flip) in flips.iter().chain(&header_flips) {
                        sram[at % bytes.len()] ^= flip;
                    }
                }
                let booted = BootedPe::boot(&mut memory[..WORDS]);
                if let Ok(mut pe) = booted {
                    let mut out = TickOutput::default();
                    for tick in 0..mapping.steps.min(20) {
                        pe.inject(tick * 37 % 300);
                        pe.silence(tick + 10);
                        pe.tick(&mut out);
                        keys.iter().for_each(|&key| pe.packet(key));
                    }
                }
                prop_assert!(memory[WORDS..].iter().all(|&w| w == CANARY), "PE {} wrote past its SRAM", image.pe);
            }
        }
    }
}
