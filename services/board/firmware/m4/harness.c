/*
 * Runs the PE program on an emulated Cortex-M4F (QEMU's mps2-an386 board) on recorded traces:
 * for each PE its SRAM at boot and the events it received (ticks, packets, host messages), read
 * from `trace.bin`; it writes every call the program made to the hardware layer, and the
 * instructions each event took, to `m4.bin`. Files go through Arm semihosting. The format is
 * written and read by services/board/src/m4.rs.
 *
 * Instructions are counted with SysTick under QEMU's `-icount shift=0`, where one instruction
 * takes one nanosecond of virtual time; SysTick runs from the board's 25 MHz clock, so one count
 * is 40 instructions. The harness measures that ratio on a loop of known length and reports it.
 */
#include "../hal.h"
#include "../s2pe.h"

#include <stdint.h>

/* ---- semihosting ---- */

static int32_t semihost(uint32_t op, const void *args) {
    register uint32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = args;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return (int32_t)r0;
}
enum { SYS_OPEN = 0x01, SYS_WRITE = 0x05, SYS_READ = 0x06, SYS_EXIT = 0x18 };
enum { OPEN_READ_BINARY = 1, OPEN_WRITE_BINARY = 5 };
#define EXIT_SUCCESS_REASON 0x20026u /* ADP_Stopped_ApplicationExit */
#define EXIT_FAILURE_REASON 0x20024u /* ADP_Stopped_InternalError */

static int32_t open_file(const char *name, uint32_t length, uint32_t mode) {
    uint32_t args[3] = { (uint32_t)name, mode, length };
    return semihost(SYS_OPEN, args);
}

static __attribute__((noreturn)) void finish(uint32_t reason) {
    for (;;) {
        semihost(SYS_EXIT, (const void *)reason);
    }
}

static int32_t input, output;

static void read_exact(void *into, uint32_t bytes) {
    uint32_t args[3] = { (uint32_t)input, (uint32_t)into, bytes };
    if (semihost(SYS_READ, args) != 0) {
        finish(EXIT_FAILURE_REASON);
    }
}
static uint32_t read_word(void) {
    uint32_t word;
    read_exact(&word, 4);
    return word;
}

static uint32_t out_buffer[16384];
static uint32_t out_words;
static void flush_output(void) {
    uint32_t args[3] = { (uint32_t)output, (uint32_t)out_buffer, 4 * out_words };
    if (out_words > 0 && semihost(SYS_WRITE, args) != 0) {
        finish(EXIT_FAILURE_REASON);
    }
    out_words = 0;
}
static void put(uint32_t word) {
    if (out_words == sizeof out_buffer / 4) {
        flush_output();
    }
    out_buffer[out_words++] = word;
}

/* ---- instruction counting ---- */

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define CPACR (*(volatile uint32_t *)0xE000ED88u)

static uint32_t elapsed(uint32_t before, uint32_t after) { return (before - after) & 0x00FFFFFFu; }

/* Counts spent in this harness's hardware layer during the current event: writing a call out
 * over semihosting is not what the chip's layer costs, so it is taken out of the event's count
 * (services/board/src/m4.rs adds the chip's own cost of each call). */
static uint32_t hal_counts;
#define HAL_BEGIN uint32_t hal_start = SYST_CVR
#define HAL_END hal_counts += elapsed(hal_start, SYST_CVR)

/* ---- the hardware layer: every call is written out ---- */

enum { TAG_SPIKE = 'S', TAG_DRAM = 'D', TAG_LIVE = 'L', TAG_END = 'E' };

void hal_send_spike(uint32_t key) {
    HAL_BEGIN;
    put(TAG_SPIKE);
    put(key);
    HAL_END;
}

void hal_dram_write(uint64_t address, const void *data, uint32_t bytes) {
    HAL_BEGIN;
    put(TAG_DRAM);
    put((uint32_t)address);
    put((uint32_t)(address >> 32));
    put(bytes);
    for (uint32_t k = 0; k < bytes / 4; k++) {
        put(((const uint32_t *)data)[k]);
    }
    HAL_END;
}

void hal_live_spikes(uint32_t key, const uint32_t *bits, uint32_t words) {
    HAL_BEGIN;
    put(TAG_LIVE);
    put(key);
    put(words);
    for (uint32_t k = 0; k < words; k++) {
        put(bits[k]);
    }
    HAL_END;
}

/* 1 + 2 * LOOPS instructions: a mov, then a subs and a taken-or-not bne per round. */
#define CALIBRATION_LOOPS 1000000u
static uint32_t calibrate(void) {
    uint32_t before = SYST_CVR;
    uint32_t rounds = CALIBRATION_LOOPS;
    __asm__ volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(rounds) : : "cc");
    return elapsed(before, SYST_CVR);
}

/* ---- the replay ---- */

#define TRACE_MAGIC 0x52543253u  /* "S2TR" */
#define OUTPUT_MAGIC 0x344D3253u /* "S2M4" */
#define MAX_SRAM_WORDS (128u * 1024u / 4u)
#define EVENT_CHUNK 1024u
enum { EVENT_TICK = 1, EVENT_PACKET = 2, EVENT_INJECT = 3, EVENT_SILENCE = 4 };

static uint32_t sram[MAX_SRAM_WORDS];
static uint32_t events[2 * EVENT_CHUNK];

static void replay_pe(void) {
    uint32_t pe = read_word(), words = read_word();
    if (words > MAX_SRAM_WORDS) {
        finish(EXIT_FAILURE_REASON);
    }
    read_exact(sram, 4 * words);
    uint32_t count = read_word();
    int32_t status = s2pe_boot((uint8_t *)sram, 4 * words);
    put(pe);
    put((uint32_t)status);
    for (uint32_t done = 0; done < count;) {
        uint32_t take = count - done < EVENT_CHUNK ? count - done : EVENT_CHUNK;
        read_exact(events, 8 * take);
        for (uint32_t k = 0; k < take && status == S2PE_OK; k++) {
            uint32_t tag = events[2 * k], argument = events[2 * k + 1];
            hal_counts = 0;
            uint32_t before = SYST_CVR;
            switch (tag) {
            case EVENT_TICK: s2pe_tick((uint8_t *)sram); break;
            case EVENT_PACKET: s2pe_packet((uint8_t *)sram, argument); break;
            case EVENT_INJECT: s2pe_inject((uint8_t *)sram, argument); break;
            case EVENT_SILENCE: s2pe_silence((uint8_t *)sram, argument); break;
            default: finish(EXIT_FAILURE_REASON);
            }
            uint32_t after = SYST_CVR;
            put(TAG_END);
            /* The program's own counts; it may come out below 0 by a count or two, as both are
             * known to a count. */
            put(elapsed(before, after) - hal_counts);
        }
        done += take;
    }
}

int main(void) {
    static const char trace_name[] = "trace.bin", output_name[] = "m4.bin";
    input = open_file(trace_name, sizeof trace_name - 1, OPEN_READ_BINARY);
    output = open_file(output_name, sizeof output_name - 1, OPEN_WRITE_BINARY);
    if (input < 0 || output < 0 || read_word() != TRACE_MAGIC) {
        finish(EXIT_FAILURE_REASON);
    }
    put(OUTPUT_MAGIC);
    put(calibrate());
    put(1 + 2 * CALIBRATION_LOOPS);
    for (uint32_t pes = read_word(); pes > 0; pes--) {
        replay_pe();
    }
    flush_output();
    finish(EXIT_SUCCESS_REASON);
}

/* ---- start-up: the vector table, the FPU in MODEL.md's mode, .data and .bss ---- */

extern uint32_t __data_load[], __data_start[], __data_end[], __bss_start[], __bss_end[], __stack_top[];

void reset(void) {
    CPACR |= 0xFu << 20; /* CP10 and CP11: the FPU, full access */
    __asm__ volatile("dsb\n\tisb");
    /* FPSCR 0 until the program sets its own mode (s2pe_boot, s2pe_tick). */
    __asm__ volatile("vmsr fpscr, %0" : : "r"(0u));
    for (uint32_t *from = __data_load, *to = __data_start; to < __data_end;) {
        *to++ = *from++;
    }
    for (uint32_t *at = __bss_start; at < __bss_end;) {
        *at++ = 0;
    }
    SYST_RVR = 0x00FFFFFFu;
    SYST_CVR = 0;
    SYST_CSR = 0x5u; /* enabled, processor clock, no interrupt */
    main();
    finish(EXIT_FAILURE_REASON);
}

static void fault(void) { finish(EXIT_FAILURE_REASON); }

__attribute__((section(".vectors"), used)) static void (*const vectors[16])(void) = {
    (void (*)(void))__stack_top, reset, fault, fault, fault, fault, fault, 0, 0, 0, 0, fault, fault, 0, fault, fault,
};
