#!/usr/bin/env python3
"""Inputs for lifelong benchmarks, and a runner for a lifelong peer built elsewhere.

    peer.py scen MAP N SEED OUT.scen
        N rows of distinct random starts and distinct random goals in the largest connected
        part of MAP (MovingAI .scen, optimal lengths by BFS): the robots of a lifelong run.
    peer.py rhcr-inputs MAP SCEN N ERRANDS.jsonl OUTDIR
        RHCR's inputs for the same fleet: MAP in RHCR's grid format with every free cell an
        endpoint (its errands are uniformly random free cells, as qfleet's default stream),
        and its agents file with the first N rows of SCEN as starts and, as each robot's first
        errand, the one qfleet handed it at tick 0 (from `plan --lifelong --errands-out`), or
        with ERRANDS `-` the goal of its SCEN row.
    peer.py rhcr-run BINARY OUTDIR MAP_STEM N STEPS SEED [ARGS...]
        Run an RHCR `lifelong` binary given by path on those inputs (KIVA scenario, no
        rotation) and print one JSON line: errands done, throughput, wall time.

Nothing here fetches or builds a peer; BINARY is whatever the user built.
"""

import collections
import json
import os
import random
import re
import subprocess
import sys
import time


def read_map(path):
    with open(path) as f:
        lines = [l.rstrip("\r\n") for l in f]
    height = int(lines[1].split()[1])
    width = int(lines[2].split()[1])
    if lines[3].strip() != "map":
        sys.exit(f"{path}:4: expected `map`")
    rows = lines[4 : 4 + height]
    free = [[ch in ".G" for ch in row[:width]] for row in rows]
    return width, height, free


def bfs(width, height, free, start):
    dist = {start: 0}
    queue = collections.deque([start])
    while queue:
        x, y = queue.popleft()
        for nx, ny in ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)):
            if 0 <= nx < width and 0 <= ny < height and free[ny][nx] and (nx, ny) not in dist:
                dist[(nx, ny)] = dist[(x, y)] + 1
                queue.append((nx, ny))
    return dist


def largest_part(width, height, free):
    seen, best = set(), []
    for y in range(height):
        for x in range(width):
            if free[y][x] and (x, y) not in seen:
                part = list(bfs(width, height, free, (x, y)))
                seen.update(part)
                if len(part) > len(best):
                    best = part
    return sorted(best, key=lambda p: (p[1], p[0]))


def scen(map_path, n, seed, out):
    width, height, free = read_map(map_path)
    part = largest_part(width, height, free)
    if n > len(part):
        sys.exit(f"{map_path}: {n} robots do not fit in {len(part)} connected free cells")
    rng = random.Random(seed)
    starts = rng.sample(part, n)
    goals = rng.sample(part, n)
    name = os.path.basename(map_path)
    with open(out, "w") as f:
        f.write("version 1\n")
        for (sx, sy), (gx, gy) in zip(starts, goals):
            d = bfs(width, height, free, (sx, sy))[(gx, gy)]
            f.write(f"0\t{name}\t{width}\t{height}\t{sx}\t{sy}\t{gx}\t{gy}\t{d}\n")


def rhcr_inputs(map_path, scen_path, n, errands_path, outdir):
    width, height, free = read_map(map_path)
    os.makedirs(outdir, exist_ok=True)
    stem = os.path.splitext(os.path.basename(map_path))[0]
    endpoints = sum(row.count(True) for row in free)
    with open(os.path.join(outdir, stem + ".map"), "w") as f:
        f.write(f"{height},{width}\n{endpoints}\n{n}\n1000000\n")
        for row in free:
            f.write("".join("e" if c else "@" for c in row) + "\n")
    starts = []
    with open(scen_path) as f:
        for line in f.readlines()[1:]:
            fields = line.split("\t")
            if len(fields) == 9:
                starts.append((int(fields[4]), int(fields[5])))
    first = {}
    if errands_path == "-":
        with open(scen_path) as f:
            rows = [l.split("\t") for l in f.readlines()[1:]]
        first = {r: (int(x[6]), int(x[7])) for r, x in enumerate(rows) if len(x) == 9}
    else:
        with open(errands_path) as f:
            for line in f:
                e = json.loads(line)
                if e["assigned_tick"] == 0 and e["robot"] not in first:
                    first[e["robot"]] = (e["cell"]["x"], e["cell"]["y"])
    if len(starts) < n or len(first) < n:
        sys.exit(f"need {n} starts and first errands, found {len(starts)} and {len(first)}")
    with open(os.path.join(outdir, f"{stem}_rotation=0_{n}.agents"), "w") as f:
        f.write(f"{n}\n")
        for r in range(n):
            (sx, sy), (gx, gy) = starts[r], first[r]
            f.write(f"{sy * width + sx},-1,{gy * width + gx}\n")


def rhcr_run(binary, outdir, stem, n, steps, seed, extra):
    cmd = [
        binary, "-m", os.path.join(outdir, stem + ".map"), "-k", str(n), "--scenario=KIVA",
        f"--simulation_time={steps}", f"--seed={seed}", "-o", os.path.join(outdir, f"out-{n}-{seed}"),
    ] + extra
    began = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.monotonic() - began
    done = sum(int(m) for m in re.findall(r"^(\d+) tasks has been finished", proc.stdout, re.M))
    congested = "Too many traffic jams" in proc.stdout
    last = re.findall(r"^Timestep (\d+)", proc.stdout, re.M)
    print(json.dumps({
        "peer": "rhcr", "command": " ".join(cmd), "exit": proc.returncode, "robots": n,
        "steps": steps, "errands_done": done, "throughput": round(done / steps, 3),
        "congested": congested, "last_window": int(last[-1]) if last else None,
        "wall_s": round(wall, 1),
    }))
    with open(os.path.join(outdir, f"rhcr-{n}-{seed}.log"), "w") as f:
        f.write(proc.stdout)
        f.write(proc.stderr)


def main(argv):
    if len(argv) >= 5 and argv[0] == "scen":
        scen(argv[1], int(argv[2]), int(argv[3]), argv[4])
    elif len(argv) == 6 and argv[0] == "rhcr-inputs":
        rhcr_inputs(argv[1], argv[2], int(argv[3]), argv[4], argv[5])
    elif len(argv) >= 7 and argv[0] == "rhcr-run":
        rhcr_run(argv[1], argv[2], argv[3], int(argv[4]), int(argv[5]), int(argv[6]), argv[7:])
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main(sys.argv[1:])
