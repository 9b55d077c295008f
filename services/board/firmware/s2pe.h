/*
 * The s2gate PE program: one SpiNNaker2 processing element runs the neurons or spike sources of
 * its memory image (services/board/LAYOUT.md) by the model of proto/MODEL.md, bit for bit.
 *
 * The program keeps no state of its own outside the image's state region, so one copy of the
 * code serves every PE of an emulated chip, and the emulator can look at a PE's whole state in
 * its SRAM. The runtime around it calls, for each PE:
 *
 *   s2pe_boot                       once, before tick 0
 *   then for each tick t:
 *     s2pe_inject / s2pe_silence    host messages for tick t (live runs)
 *     s2pe_tick                     the timer tick: update, send spikes, record
 *     s2pe_packet                   for every packet sent at tick t, before tick t + 1
 */
#ifndef S2GATE_S2PE_H
#define S2GATE_S2PE_H

#include <stdint.h>

#define S2PE_IMAGE_MAGIC 0x45503253u /* "S2PE", little-endian */
#define S2PE_IMAGE_VERSION 9u
/* Bytes of the state region the program keeps for the PE, and per neuron on a neuron PE. */
#define S2PE_STATE_BYTES_PER_PE 184u
#define S2PE_STATE_BYTES_PER_NEURON 120u
#define S2PE_STATE_BYTES_PER_PROGRAM 4u
/* Per current of a neuron PE with injected currents: a step list's cursor (after a copy of its
 * parameter records, one per neuron, whose biases are those in force). */
#define S2PE_STATE_BYTES_PER_CURRENT 4u

/* Why s2pe_boot refused an image (the emulator names each in its ChipError::Firmware). */
enum s2pe_status {
    S2PE_OK = 0,
    S2PE_BAD_MAGIC = 1,
    S2PE_BAD_VERSION = 2,
    S2PE_BAD_KIND = 3,
    S2PE_TOO_MANY_NEURONS = 4,
    S2PE_REGION_OUTSIDE_SRAM = 5,
    S2PE_REGION_TRUNCATED = 6,
    S2PE_BAD_PARAMS = 7,
    S2PE_BAD_TABLE_ENTRY = 8,
    S2PE_BAD_SYNAPSE_ROW = 9,
    S2PE_BAD_PROGRAM = 10,
    S2PE_BAD_RECORDING = 11,
    S2PE_STATE_TOO_SMALL = 12,
    S2PE_REGIONS_OVERLAP = 13,
    S2PE_BAD_CURRENT = 14
};

/*
 * Check the image in `sram` (`sram_bytes` long, 4-byte aligned) so that no later call reads or
 * writes outside it — its regions in header order, disjoint, inside the SRAM, every count and
 * index inside its region — then set the state of tick 0. Returns an s2pe_status.
 */
int32_t s2pe_boot(uint8_t *sram, uint32_t sram_bytes);

/* Run the PE's next tick. Only after a successful boot, and at most the timer region's ticks. */
void s2pe_tick(uint8_t *sram);

/* A multicast packet with routing key `key` arrived, sent during the tick that just ran. */
void s2pe_packet(uint8_t *sram, uint32_t key);

/* Live: the host injects a spike of local source `neuron` at the coming tick (others ignored). */
void s2pe_inject(uint8_t *sram, uint32_t neuron);

/* Live: the host silences this source PE's programs from tick `from` on (injections still fire). */
void s2pe_silence(uint8_t *sram, uint32_t from);

#endif
