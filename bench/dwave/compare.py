"""Run dwave-samplers and qfleet's annealer on one COO file and print ns/update side by side.

Also checks that the COO file loads in dimod with our energies: a few of our samples are
re-evaluated by dimod (plus the `# offset=` comment, which dimod's reader skips), and dwave's
best sample is re-evaluated by `qfleet-coordinator qubo energy`.
"""

import argparse
import json
import os
import platform
import re
import resource
import statistics
import subprocess
import time

import dimod
from dimod.serialization import coo
from dwave.samplers import SimulatedAnnealingSampler


def load_bqm(path):
    with open(path) as f:
        text = f.read()
    bqm = coo.loads(text)
    match = re.search(r"^#\s*offset=(\S+)", text, re.M)
    if match:
        bqm.offset = float(match.group(1))
    return bqm


def run_dwave(bqm, reads, sweeps, seed):
    sampler = SimulatedAnnealingSampler()
    cpu = time.process_time()
    start = time.perf_counter()
    result = sampler.sample(bqm, num_reads=reads, num_sweeps=sweeps, seed=seed)
    seconds = time.perf_counter() - start
    return seconds, time.process_time() - cpu, result


def run_qfleet(binary, path, reads, sweeps, threads, seed, samples_out):
    cmd = [binary, "qubo", "solve", path, "--solver", "sa", "--reads", str(reads),
           "--sweeps", str(sweeps), "--threads", str(threads), "--seed", str(seed),
           "--samples-out", samples_out]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return json.loads(out), cpu


def check_energies(bqm, binary, path, samples_out, dwave_best):
    order = sorted(bqm.variables)
    worst = 0.0
    with open(samples_out) as f:
        lines = [line.split() for line in f][:5]
    for energy, bits in lines:
        sample = {v: int(bits[i]) for i, v in enumerate(order)}
        worst = max(worst, abs(bqm.energy(sample) - float(energy)))
    bits = "".join(str(int(dwave_best[v])) for v in range(len(order)))
    ours = float(subprocess.run([binary, "qubo", "energy", path, bits], check=True,
                                capture_output=True, text=True).stdout)
    worst = max(worst, abs(ours - bqm.energy(dwave_best)))
    return len(lines) + 1, worst


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--coo", required=True)
    ap.add_argument("--bin", required=True)
    ap.add_argument("--reads", type=int, default=100)
    ap.add_argument("--sweeps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--work", required=True)
    args = ap.parse_args()

    bqm = load_bqm(args.coo)
    n = len(bqm.variables)
    if sorted(bqm.variables) != list(range(n)):
        raise SystemExit("COO variables are not 0..n-1")
    updates = n * args.reads * args.sweeps
    rows = {"dwave-samplers (1 thread)": [], "qfleet sa --threads 1": [], "qfleet sa --threads 2": []}
    cpu = {k: [] for k in rows}
    bests = {k: [] for k in rows}
    best = {k: float("inf") for k in rows}
    dwave_best = None
    samples_out = os.path.join(args.work, "samples.txt")
    for rep in range(args.repeats):
        seconds, cpu_seconds, result = run_dwave(bqm, args.reads, args.sweeps, seed=rep + 1)
        rows["dwave-samplers (1 thread)"].append(seconds)
        cpu["dwave-samplers (1 thread)"].append(cpu_seconds)
        bests["dwave-samplers (1 thread)"].append(result.first.energy)
        if result.first.energy < best["dwave-samplers (1 thread)"]:
            best["dwave-samplers (1 thread)"] = result.first.energy
            dwave_best = result.first.sample
        for threads in (1, 2):
            key = f"qfleet sa --threads {threads}"
            line, cpu_seconds = run_qfleet(args.bin, args.coo, args.reads, args.sweeps, threads, rep + 1,
                                           samples_out)
            rows[key].append(line["seconds"])
            cpu[key].append(cpu_seconds)
            bests[key].append(line["best_energy"])
            best[key] = min(best[key], line["best_energy"])

    checked, worst = check_energies(bqm, args.bin, args.coo, samples_out, dwave_best)
    print(f"problem: {n} variables, {len(bqm.quadratic)} couplings; {args.reads} reads x "
          f"{args.sweeps} sweeps; {args.repeats} repeats, seeds 1..{args.repeats}")
    print(f"dimod {dimod.__version__}, python {platform.python_version()}")
    print(f"energy check: {checked} samples re-evaluated across dimod and qfleet, "
          f"max |difference| = {worst:.3g}")
    print("wall = median wall-clock solve time; cpu = median process CPU time (all threads);")
    print("best = lowest energy over the repeats; median best = median of each repeat's best")
    base = statistics.median(rows["dwave-samplers (1 thread)"])
    print(f"{'solver':<28}{'wall s':>8}{'ns/update':>11}{'speed-up':>10}{'cpu ns/upd':>12}"
          f"{'best':>16}{'median best':>16}")
    for key, times in rows.items():
        med = statistics.median(times)
        cpu_ns = statistics.median(cpu[key]) * 1e9 / updates
        print(f"{key:<28}{med:>8.3f}{med * 1e9 / updates:>11.2f}{base / med:>9.2f}x{cpu_ns:>12.2f}"
              f"{best[key]:>16.6f}{statistics.median(bests[key]):>16.6f}")
    if worst > 1e-6:
        raise SystemExit("energies disagree between dimod and qfleet")


if __name__ == "__main__":
    main()
