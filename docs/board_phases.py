#!/usr/bin/env python3
"""The board path's phases (map, load, run, read) for the sequence generator at N = 16 ... 4096,
150 steps: `s2 board run --board ADDR` against an `s2-board-emu` process started once (a warm
board; each run a fresh host process, so nothing is cached on the host), median of --trials runs;
a Markdown table and an SVG plot. With --before, an earlier build's two binaries are measured in
the same run, alternating with these, so that machine noise falls on both alike.

    python3 docs/board_phases.py --bin target/release [--before OLD/target/release] [--svg docs/board-phases.svg]
"""

import argparse
import re
import statistics
import subprocess
import tempfile
from pathlib import Path

PHASES = ("map", "load", "run", "read")
SIZES = (16, 64, 256, 1024, 4096)
LINE = re.compile(
    r"board: (\d+) PEs, (\d+) bytes loaded; map ([\d.]+) ms, load ([\d.]+) ms, run ([\d.]+) ms, read ([\d.]+) ms"
)


def phases(s2, board, job):
    """One board run of `job`: PEs and the four phase times in ms."""
    out = subprocess.run(
        [s2, "board", "run", job, "--board", board, "--summary-json"], capture_output=True, text=True, check=True
    )
    found = LINE.search(out.stderr)
    if not found:
        raise SystemExit(f"{s2}: no phase line in:\n{out.stderr}")
    pes, _, *times = found.groups()
    return int(pes), [float(t) for t in times]


def median_phases(s2, board, job, trials):
    runs = [phases(s2, board, job) for _ in range(trials)]
    return runs[0][0], [statistics.median(r[1][k] for r in runs) for k in range(len(PHASES))]


def svg(rows, labels, path):
    """Log-log lines of each phase against N, one style per binary."""
    width, height, left, bottom, top, right = 640, 400, 60, 40, 20, 110
    values = [t for row in rows.values() for times in row.values() for t in times[1] if t > 0]
    lo, hi = min(values) / 1.5, max(values) * 1.5
    import math

    def x(n):
        return left + (math.log(n) - math.log(SIZES[0])) / (math.log(SIZES[-1]) - math.log(SIZES[0])) * (
            width - left - right
        )

    def y(ms):
        return top + (math.log(hi) - math.log(max(ms, lo))) / (math.log(hi) - math.log(lo)) * (height - top - bottom)

    colours = {"map": "#1b9e77", "load": "#d95f02", "run": "#7570b3", "read": "#e7298a"}
    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
        'font-family="sans-serif" font-size="11">',
        f'<rect width="{width}" height="{height}" fill="white"/>',
    ]
    decade = 10 ** math.floor(math.log10(lo))
    while decade <= hi:
        if decade >= lo:
            parts.append(
                f'<line x1="{left}" x2="{width - right}" y1="{y(decade):.1f}" y2="{y(decade):.1f}" stroke="#ddd"/>'
            )
            parts.append(f'<text x="{left - 6}" y="{y(decade) + 4:.1f}" text-anchor="end">{decade:g} ms</text>')
        decade *= 10
    for n in SIZES:
        parts.append(f'<text x="{x(n):.1f}" y="{height - bottom + 16}" text-anchor="middle">{n}</text>')
    parts.append(
        f'<text x="{(left + width - right) / 2}" y="{height - 6}" text-anchor="middle">'
        "sequence-generator nodes N (150 steps)</text>"
    )
    for style, label in zip(("", 'stroke-dasharray="5,4"'), labels):
        for k, phase in enumerate(PHASES):
            points = " ".join(f"{x(n):.1f},{y(rows[label][n][1][k]):.1f}" for n in SIZES)
            parts.append(
                f'<polyline points="{points}" fill="none" stroke="{colours[phase]}" stroke-width="2" {style}/>'
            )
    for k, phase in enumerate(PHASES):
        parts.append(
            f'<line x1="{width - right + 10}" x2="{width - right + 30}" y1="{top + 16 * k + 8}" '
            f'y2="{top + 16 * k + 8}" stroke="{colours[phase]}" stroke-width="2"/>'
        )
        parts.append(f'<text x="{width - right + 34}" y="{top + 16 * k + 12}">{phase}</text>')
    for k, (style, label) in enumerate(zip(("", 'stroke-dasharray="5,4"'), labels)):
        at = top + 16 * (len(PHASES) + 1 + k) + 8
        parts.append(
            f'<line x1="{width - right + 10}" x2="{width - right + 30}" y1="{at}" y2="{at}" stroke="black" {style}/>'
        )
        parts.append(f'<text x="{width - right + 34}" y="{at + 4}">{label}</text>')
    parts.append("</svg>")
    Path(path).write_text("\n".join(parts) + "\n")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bin", required=True, help="the folder of the s2 and s2-board-emu binaries measured")
    parser.add_argument("--before", help="the same folder of an earlier build, measured alongside")
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--svg", help="write the plot here")
    args = parser.parse_args()
    folders = {"after": Path(args.bin)} | ({"before": Path(args.before)} if args.before else {})
    rows = {label: {} for label in folders}
    boards = {}
    try:
        for label, folder in folders.items():
            emulator = subprocess.Popen(
                [folder / "s2-board-emu", "--listen", "127.0.0.1:0"], stdout=subprocess.PIPE, text=True
            )
            boards[label] = (emulator, emulator.stdout.readline().split()[-1].removeprefix("udp/"))
        with tempfile.TemporaryDirectory() as tmp:
            for n in SIZES:
                job = Path(tmp) / f"seqgen-{n}.json"
                design = subprocess.run(
                    [folders["after"] / "s2", "seqgen", "design", "--nodes", str(n), "--steps", "150"],
                    capture_output=True,
                    text=True,
                    check=True,
                )
                job.write_text(design.stdout)
                for label, folder in folders.items():
                    rows[label][n] = median_phases(folder / "s2", boards[label][1], str(job), args.trials)
    finally:
        for emulator, _ in boards.values():
            emulator.kill()
            emulator.wait()
    labels = list(folders)
    header = "| N | PEs | " + " | ".join(f"{p} ms ({label})" for p in PHASES for label in labels) + " |"
    print(header)
    print("|" + "---:|" * (2 + len(PHASES) * len(labels)))
    for n in SIZES:
        cells = [f"{rows[label][n][1][k]:.2f}" for k in range(len(PHASES)) for label in labels]
        print(f"| {n} | {rows['after'][n][0]} | " + " | ".join(cells) + " |")
    if args.svg:
        svg(rows, labels, args.svg)


if __name__ == "__main__":
    main()
