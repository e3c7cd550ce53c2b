#!/usr/bin/env bash
# Firmware example + cost report on an emulated Cortex-M4F (QEMU mps2-an386), issue 9.
#
# 1. The host program (mcu/host) writes the test vectors and the host's outputs.
# 2. The firmware (mcu/, thumbv7em-none-eabihf) is built at opt-level 3 (profile release) and
#    "s" (profile size) with the vectors embedded, run in QEMU with -icount shift=0, and its
#    semihosting output is compared with the host's (scripts/mcu_compare.py; any mismatch fails).
# 3. Footprint probes (size_* binaries) are measured (scripts/mcu_size.py), the example is
#    checked for f64 soft-float calls (scripts/mcu_softfloat.py).
# 4. The last line is machine-readable:
#    instructions_per_update pipeline=N orientation6d=N chain_step=N flash_bytes=N
#    (opt-level 3 counts; chain_step = per link of the 6-link chain; flash_bytes = the pipeline's
#    .text+.rodata+.data over an empty cortex-m-rt firmware at opt-level "s").
#
# Needs: qemu-system-arm (Debian qemu-system-arm), python3, rustup target thumbv7em-none-eabihf.
# Environment: IMU_MCU_TARGET_DIR (default mcu/target), IMU_MCU_QEMU_TIMEOUT_S (default 900).
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
target_dir="${IMU_MCU_TARGET_DIR:-$repo/mcu/target}"
out="$target_dir/mcu-bench"
timeout_s="${IMU_MCU_QEMU_TIMEOUT_S:-900}"
mkdir -p "$out"

die() { echo "mcu-bench: error: $*" >&2; exit 1; }
command -v qemu-system-arm >/dev/null || die "qemu-system-arm not found (Debian: apt-get install qemu-system-arm)"
command -v python3 >/dev/null || die "python3 not found"
if command -v rustup >/dev/null && ! rustup target list --installed | grep -qx thumbv7em-none-eabihf; then
  die "Rust target thumbv7em-none-eabihf missing (rustup target add thumbv7em-none-eabihf)"
fi

host_triple="$(rustc -vV | sed -n 's/^host: //p')"
cd "$repo/mcu"
export CARGO_TARGET_DIR="$target_dir"

echo "mcu-bench: unit tests of the vector format (host)"
cargo test --quiet -p imu-mcu --lib --target "$host_triple"

echo "mcu-bench: host vectors and expected outputs"
cargo build --quiet -p imu-mcu-host --target "$host_triple"
"$target_dir/$host_triple/debug/imu-mcu-host" "$out"
export IMU_MCU_VECTORS="$out/vectors.bin"

run_fw() { # profile -> $out/example-<profile>.txt
  local profile="$1" dir="$2"
  cargo build --quiet --profile "$profile" --bins
  local log="$out/example-$profile.txt"
  local rc=0
  timeout "$timeout_s" qemu-system-arm -machine mps2-an386 -cpu cortex-m4 -nographic \
    -monitor none -serial none -icount shift=0 -semihosting-config enable=on,target=native \
    -kernel "$target_dir/thumbv7em-none-eabihf/$dir/example" >"$log" || rc=$?
  if [ "$rc" -ne 0 ] || ! grep -qx done "$log"; then
    grep -v '^out ' "$log" >&2 || true
    die "firmware ($profile) exited with $rc or did not finish (log: $log)"
  fi
  grep -q '^calibration loop=10000x12 counts=3000 ' "$log" \
    || die "SysTick calibration off ($profile): $(grep '^calibration' "$log")"
  python3 "$repo/scripts/mcu_compare.py" "$out/expected.txt" "$log" \
    || die "firmware ($profile) outputs differ from the host's"
}

echo "mcu-bench: firmware at opt-level 3 (profile release)"
run_fw release release
echo "mcu-bench: firmware at opt-level s (profile size)"
run_fw size size

# The comparison must be able to fail: one changed value must be reported as a mismatch.
awk 'done == 0 && $1 == "out" && NF > 3 { $4 = ($4 == "3f800000" ? "40000000" : "3f800000"); done = 1 } { print }' \
  "$out/example-release.txt" >"$out/example-corrupted.txt"
if python3 "$repo/scripts/mcu_compare.py" "$out/expected.txt" "$out/example-corrupted.txt" >/dev/null 2>&1; then
  die "mcu_compare.py accepted a corrupted output"
fi
echo "mcu-bench: comparison rejects a corrupted value (checked)"

size_lines() { # profile dir
  local d="$target_dir/thumbv7em-none-eabihf/$2"
  python3 "$repo/scripts/mcu_size.py" "$1" "$d/size_base" pipeline="$d/size_pipeline" \
    orientation6d="$d/size_orientation6d" chain_2links="$d/size_chain_2" \
    chain_6links="$d/size_chain_6" chain_32links="$d/size_chain_32" firmware_6links="$d/size_firmware" \
    mag_calibration="$d/size_mag_calibration"
}

echo
echo "== instruction counts (1 SysTick count = 40 instructions; empty-loop baseline subtracted)"
for p in release size; do
  grep -E '^(calibration|baseline|count|stack) ' "$out/example-$p.txt" | sed "s/^/[$p] /"
done
echo
echo "== footprint (bytes over an empty cortex-m-rt firmware)"
size_lines 3 release | tee "$out/size.txt"
size_lines s size | tee -a "$out/size.txt"
echo
echo "== f64 soft-float call sites in the example (opt-level 3)"
python3 "$repo/scripts/mcu_softfloat.py" "$target_dir/thumbv7em-none-eabihf/release/example"

per_unit() { # workload -> rounded instructions per unit (opt-level 3)
  local v
  v="$(sed -n "s/^count $1 .* instructions_per_unit=\([0-9.-]*\)$/\1/p" "$out/example-release.txt")"
  [ -n "$v" ] || die "no count for $1"
  printf '%.0f' "$v"
}
flash="$(sed -n 's/^size s pipeline .* flash=\([0-9]*\) .*$/\1/p' "$out/size.txt")"
echo
echo "instructions_per_update pipeline=$(per_unit pipeline) orientation6d=$(per_unit orientation6d) chain_step=$(per_unit chain_6links) flash_bytes=$flash"
