/*
 * The hardware layer of the s2gate PE program: the only functions the program calls that touch
 * the chip. Each place that runs the program implements them: the board emulator (natively, in
 * Rust: services/board/src/firmware.rs), the Cortex-M4F test harness (qemu/harness.c), and a port
 * to a physical board (PORTING.md).
 *
 * The other direction, the chip's events reaching the program (boot, the tick timer, a received
 * multicast packet, a host message), are the entry points of s2pe.h, which the runtime around the
 * program calls.
 */
#ifndef S2GATE_HAL_H
#define S2GATE_HAL_H

#include <stdint.h>

/*
 * Send one multicast packet carrying routing key `key` (this PE's key | neuron). The chip's router
 * delivers it to every PE of this PE's routing entry, where the runtime calls s2pe_packet(key)
 * after the current tick and before the next.
 */
void hal_send_spike(uint32_t key);

/*
 * Write `bytes` bytes (a multiple of 4) from `data` to board DRAM at byte `address` (a DMA
 * transfer on the chip). The data may be reused as soon as the call returns.
 */
void hal_dram_write(uint64_t address, const void *data, uint32_t bytes);

/*
 * Hand the tick's spike bitfield of this recording PE to the host's live stream, if the host
 * registered one (bit i of word i/32 = local neuron i spiked); called in the ticks where the PE
 * spiked. DRAM keeps the truth; this copy may be lost.
 */
void hal_live_spikes(uint32_t key, const uint32_t *bits, uint32_t words);

#endif
