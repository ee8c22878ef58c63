#!/usr/bin/env bash
# Side-by-side: qfleet's simulated annealer against dwave-samplers' SimulatedAnnealingSampler
# on the same random 2000-variable QUBO (about 10 couplings per variable), same reads and
# sweeps, in one go. dwave-samplers comes from PyPI into a throwaway virtual environment.
# Not part of CI. Usage: bench/dwave/run.sh [REPEATS]   (environment: VENV, WORK_DIR)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
repeats=${1:-3}
venv=${VENV:-/tmp/qfleet-dwave-venv}
work=${WORK_DIR:-$(mktemp -d /tmp/qfleet-dwave.XXXXXX)}
target=${CARGO_TARGET_DIR:-$root/target}

(cd "$root" && cargo build --release -q -p qfleet-coordinator)
bin=$target/release/qfleet-coordinator

if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install -q 'dwave-samplers==1.*' dimod
fi

coo=$work/random-2000.coo
"$bin" qubo random --variables 2000 --degree 10 --seed 1 --qubo-out "$coo"
"$venv/bin/python" "$here/compare.py" --coo "$coo" --bin "$bin" --reads 100 --sweeps 1000 \
    --repeats "$repeats" --work "$work"
