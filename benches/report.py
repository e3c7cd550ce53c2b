#!/usr/bin/env python3
"""Write BENCHMARKS.md from criterion's results and the scripts/mcu-bench.sh log.

Usage: report.py CRITERION_DIR MCU_LOG [--command CMD] > BENCHMARKS.md

CRITERION_DIR is `<target dir>/criterion`; every `*/new/benchmark.json` with its
`estimates.json` is read (the median is used: the machine is shared). Per-element times come
from each benchmark's `Throughput::Elements`, MB/s (10^6 bytes) from `Throughput::Bytes`.
Ratios: within a group that has an `ours` entry, `peer time / our time` (> 1 = we are faster).
"""
import argparse
import datetime
import json
import os
import platform
import re
import subprocess
import sys


def load(crit_dir):
    out = {}
    for root, _dirs, files in os.walk(crit_dir):
        if os.path.basename(root) != "new" or "benchmark.json" not in files:
            continue
        with open(os.path.join(root, "benchmark.json")) as f:
            b = json.load(f)
        with open(os.path.join(root, "estimates.json")) as f:
            e = json.load(f)
        out[b["full_id"]] = {
            "group": b["group_id"],
            "name": b["function_id"] or b.get("value_str") or "",
            "median_ns": e["median"]["point_estimate"],
            "throughput": b.get("throughput") or {},
        }
    return out


def fmt_ns(ns):
    if ns >= 1e6:
        return f"{ns / 1e6:.2f} ms"
    if ns >= 1e3:
        return f"{ns / 1e3:.2f} µs"
    return f"{ns:.1f} ns"


UNITS = {
    "core/pipeline": "per module-sample",
    "core/filter": "per sample",
    "core/orientation6d": "per update",
    "core/orientation9d": "per update",
    "core/joint": "per update",
    "core/chain_step": "per chain step",
    "io/replay": "per module-sample",
    "io/replay_fits_l1": "per module-sample",
}


def criterion_table(res):
    lines = ["| benchmark | time (median) | unit | throughput | vs ours |", "|---|---|---|---|---|"]
    groups = {}
    for full_id, r in sorted(res.items()):
        groups.setdefault(r["group"], []).append((full_id, r))
    order = ["proto/", "core/pipeline", "core/filter", "core/orientation6d", "core/orientation9d",
             "core/joint", "core/chain_step", "core/mag_fit", "core/hinge_fit", "io/replay",
             "io/mcap_write"]

    def rank(g):
        return next((i for i, p in enumerate(order) if g.startswith(p)), len(order)), g

    for group in sorted(groups, key=rank):
        items = sorted(groups[group], key=lambda it: (it[1]["name"] != "ours", it[0]))
        ours = next((r for _, r in items if r["name"] == "ours"), None)
        for full_id, r in items:
            tp = r["throughput"]
            ns = r["median_ns"]
            if "Elements" in tp and tp["Elements"]:
                per = ns / tp["Elements"]
                unit = UNITS.get(group, "per element")
                thr = f"{tp['Elements'] / ns * 1e3:.3g} M/s"
                shown = fmt_ns(per)
            elif "Bytes" in tp and tp["Bytes"]:
                per = ns
                unit = "per iteration"
                thr = f"{tp['Bytes'] / ns * 1e3:.1f} MB/s"
                shown = fmt_ns(ns)
            else:
                per, unit, thr, shown = ns, "per iteration", "", fmt_ns(ns)
            if group == "io/replay" and "Elements" in tp:
                # 32 modules at 1 kHz: elements / 32000 = seconds of recording.
                rec_s = tp["Elements"] / 32000.0
                thr += f"; **{rec_s / (ns * 1e-9):.0f}× real time**"
            ratio = ""
            if ours is not None and r is not ours:
                ratio = f"{r['median_ns'] / ours['median_ns']:.2f}×"
            elif r is ours:
                ratio = "1 (ours)"
            lines.append(f"| `{full_id}` | {shown} | {unit} | {thr} | {ratio} |")
    return "\n".join(lines)


def mcu_tables(log_path):
    counts, stacks, sizes, soft = {}, {}, {}, []
    final = ""
    cal = ""
    with open(log_path, encoding="utf-8", errors="replace") as f:
        for line in f:
            line = line.rstrip("\n")
            m = re.match(r"^\[(release|size)\] count (\S+) .*instructions_per_unit=([0-9.]+)$", line)
            if m:
                counts.setdefault(m.group(2), {})[m.group(1)] = float(m.group(3))
                continue
            m = re.match(r"^\[(release|size)\] stack (\S+) step_bytes=(\S+) state_bytes=(\d+)$", line)
            if m:
                stacks.setdefault(m.group(2), {})[m.group(1)] = (m.group(3), m.group(4))
                continue
            m = re.match(r"^size (\S+) (\S+) .* flash=(-?\d+) ram=(-?\d+)$", line)
            if m:
                sizes.setdefault(m.group(2), {})[m.group(1)] = (int(m.group(3)), int(m.group(4)))
                continue
            if line.startswith("[release] calibration"):
                cal = line
            if line.startswith("softfloat "):
                soft.append(line)
            if line.startswith("instructions_per_update "):
                final = line
    units = {
        "pipeline": "module-sample", "pipeline_acc_kf": "module-sample",
        "pipeline_raw": "module-sample", "orientation6d": "update", "orientation9d": "update",
        "firmware_6links": "link (all stages, 6 links)",
        "peer_ahrs_madgwick6d": "update", "peer_uf_ahrs_vqf6d": "update",
        "ref_libm_sinf_cosf": "call pair", "ref_libm_sqrtf": "call",
        "mag_calib_push": "reading",
    }
    ours6d = counts.get("orientation6d", {}).get("release")
    lines = [
        "| workload | instructions, opt 3 + LTO | instructions, opt \"s\" | per | stack per step (3 / s), bytes | state, bytes | peer / our 6D |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, c in counts.items():
        st = stacks.get(name, {})
        stack = f"{st.get('release', ('?',))[0]} / {st.get('size', ('?',))[0]}"
        state = st.get("release", ("?", "?"))[1]
        ratio = ""
        if ours6d and ("6d" in name) and name != "orientation6d":
            ratio = f"{c.get('release', 0) / ours6d:.2f}×"
        lines.append(
            f"| `{name}` | {c.get('release', float('nan')):.0f} | {c.get('size', float('nan')):.0f} "
            f"| {units.get(name, 'link (step / links)' if name.startswith('chain') else 'step')} "
            f"| {stack} | {state} | {ratio} |"
        )
    size_lines = [
        "| component | flash opt 3 | static RAM opt 3 | flash opt \"s\" | static RAM opt \"s\" |",
        "|---|---|---|---|---|",
    ]
    for name, s in sizes.items():
        f3, r3 = s.get("3", (0, 0))
        fs, rs = s.get("s", (0, 0))
        size_lines.append(f"| `{name}` | {f3} | {r3} | {fs} | {rs} |")
    return "\n".join(lines), "\n".join(size_lines), soft, final, cal


def summary(res, mcu_final):
    vals = dict(kv.split("=", 1) for kv in mcu_final.split()[1:]) if mcu_final else {}
    rows = ["| target (issue 9 / 6) | measured | met |", "|---|---|---|"]

    def row(what, value, limit, unit, higher_is_better=False):
        if value is None:
            rows.append(f"| {what} | not measured | — |")
            return
        ok = value >= limit if higher_is_better else value <= limit
        rows.append(f"| {what} | {value:.0f} {unit} | {'yes' if ok else '**no**'} |")

    get = lambda k: float(vals[k]) if k in vals else None  # noqa: E731
    row("pipeline ≤ 2 000 instructions per sample (M4F, opt 3)", get("pipeline"), 2000, "instructions")
    row("pipeline ≤ 16 KiB flash (opt \"s\")", get("flash_bytes"), 16384, "bytes")
    row("6D orientation ≤ 3 000 instructions per update (opt 3)", get("orientation6d"), 3000, "instructions")
    rep = res.get("io/replay/32_modules_1khz_csv")
    rtf = None
    if rep and rep["throughput"].get("Elements"):
        rtf = rep["throughput"]["Elements"] / 32000.0 / (rep["median_ns"] * 1e-9)
    row("replay ≥ 200× real time, 32 modules at 1 kHz, CSV out", rtf, 200, "×", higher_is_better=True)
    return "\n".join(rows)


def machine():
    model = "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    rustc = subprocess.run(["rustc", "--version"], capture_output=True, text=True).stdout.strip()
    qemu = subprocess.run(["qemu-system-arm", "--version"], capture_output=True, text=True).stdout.splitlines()
    return model, os.cpu_count(), rustc, (qemu[0] if qemu else "qemu-system-arm not found")


def main(argv):
    ap = argparse.ArgumentParser()
    ap.add_argument("criterion_dir")
    ap.add_argument("mcu_log")
    ap.add_argument("--command", default="bash benches/run.sh")
    a = ap.parse_args(argv[1:])
    res = load(a.criterion_dir)
    if not res:
        raise SystemExit(f"report: no criterion results under {a.criterion_dir}")
    counts, sizes, soft, final, cal = mcu_tables(a.mcu_log)
    model, ncpu, rustc, qemu = machine()
    load1, load5, _ = os.getloadavg()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip() or "unknown"
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".", ":!BENCHMARKS.md"],
                           capture_output=True, text=True).stdout.strip()
    commit += " with uncommitted changes" if dirty else ""
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    soft_text = "\n".join(f"    {s}" for s in soft) if soft else "    (none found)"
    print(f"""# Benchmarks

Generated {now} at commit {commit} by `{a.command}` (criterion results +
`scripts/mcu-bench.sh`); do not edit by hand, re-run the command.

**Machine:** {model}, {ncpu} logical CPUs (`nproc`), {platform.system()} {platform.release()};
{rustc}; {qemu}. The machine was shared with other builds while this ran (load average
{load1:.1f} / {load5:.1f} over 1 / 5 min when the report was written, on {ncpu} CPUs), so host
times are inflated and carry noise of tens of percent — compare rows within one run, not with
other machines. The QEMU instruction counts are exact and do not depend on load. Criterion ran
with short settings
(`--warm-up-time 1 --measurement-time 3`) and the tables show the **median**.

## Targets

{summary(res, final)}

## Host (criterion, `cargo bench -p imu-benches`)

Peers run in the same criterion run on the same data (1 kHz motion with noise and spikes,
`benches/src/lib.rs`): vqf-rs 0.3 (its default f64 build), uf-ahrs 0.2 VQF (f32), ahrs 0.8
Madgwick (f32, β = 0.1). "vs ours" = peer time / our time (> 1: ours is faster).
Our orientation filter integrates the gyro at every sample but corrects the inclination and the
bias once per 5 ms block (`OriParams::correction_period_s`; every fifth sample at 1 kHz), while
the VQF ports correct at every sample: part of the ratio is that schedule, not faster arithmetic.
The decoder benchmarks (`proto/*`) are H1's `benches/benches/proto.rs`.

{criterion_table(res)}

## Cortex-M4F (QEMU `mps2-an386`, thumbv7em-none-eabihf)

Instructions counted with `-icount shift=0` and SysTick (one count = 40 instructions,
checked every run: `{cal.replace('[release] ', '')}`), empty-loop baseline subtracted, averaged
over 1 200 updates of moving data at 1 kHz (for our orientation filter that averages four plain
updates with one that closes a 5 ms correction block). These are instructions, not cycles: on real
silicon loads, divisions and `vsqrt`/`vdiv` take more cycles. Outputs of every workload equal
the host's (scripts/mcu_compare.py, f32 tolerance; in practice bit for bit).

{counts}

Footprint: bytes a component adds to an empty cortex-m-rt firmware (`size_*` probe binaries;
flash = .text + .rodata + .data, static RAM = .data + .bss with the state in a `static`):

{sizes}

f64 soft-float (`__aeabi_d*`) call sites in the example at opt-level 3:

{soft_text}

Machine-readable line (opt-level 3 counts; chain_step = per link of the 6-link chain;
flash_bytes = the pipeline at opt-level "s"):

    {final}

Targets (issue 9): pipeline ≤ 2 000 instructions and ≤ 16 KiB flash; 6D orientation ≤ 3 000.
""")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
