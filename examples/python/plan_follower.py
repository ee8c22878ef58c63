#!/usr/bin/env python3
"""A qfleet plan-following robot written with nothing but the Zenoh Python library (eclipse-zenoh).

It joins a running fleet as robot ROBOT: it holds the robot's liveliness token, publishes its
state as JSON once a tick, takes the coordinator's window plans (which come back as JSON because
its states are JSON) and follows them one cell per tick, using the coordinator's heartbeat as
its clock. It trusts a heartbeat or plan only when it names the session id of a live
coordinator liveliness token, and names its own session id in its token and states, as the
fleet's trust rules require. It exits 0 once it has reported `arrived` at its goal for a few
ticks, and 1 if it has not arrived within --timeout-s.

It is a plan follower, not a full qfleet agent: it has no fallback. When the coordinator goes
silent its clock (the heartbeat) stops, so it holds its cell and publishes nothing new until the
coordinator is back; it never plans locally and never publishes intents. That is safe under any
timing (it only ever moves along a plan the coordinator checked, and a Rust agent in fallback
keeps out of every cell a silent peer could have reached), but a fleet of such robots waits out
a coordinator outage instead of going on. See README.md beside this file.

The message shapes are in the repository's schemas/ folder (JSON Schema, generated from the
Rust types). Example:

    qfleet-coordinator serve scenarios/paper/5x5-easy-1.toml --fleet demo &
    python3 examples/python/plan_follower.py --fleet demo --robot 1 --start 0,0 --goal 4,4
"""

import argparse
import json
import sys
import threading
import time

import zenoh

WIRE_VERSION = 1
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7481"  # qfleet-coordinator's default --listen


def cell(text):
    x, y = text.split(",")
    return [int(x), int(y)]


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--fleet", default="default", help="fleet name (default: default)")
    p.add_argument("--robot", type=int, required=True, help="robot id, as in the scenario")
    p.add_argument("--start", type=cell, required=True, help="start cell X,Y")
    p.add_argument("--goal", type=cell, required=True, help="goal cell X,Y")
    p.add_argument("--connect", default=DEFAULT_ENDPOINT, help="coordinator endpoint")
    p.add_argument("--tick-ms", type=int, default=100, help="tick length before the first heartbeat")
    p.add_argument("--timeout-s", type=float, default=60.0, help="give up after this long")
    return p.parse_args()


class Robot:
    """What the robot knows: the clock (from heartbeats) and the plans of the newest epoch."""

    def __init__(self):
        self.lock = threading.Lock()
        self.tick = None  # the newest heartbeat tick
        self.epoch = None
        self.plans = {}  # window -> plan message, for the newest epoch
        self.dropped = 0  # messages that were not valid JSON of our schema version
        self.untrusted = 0  # messages from a session that holds no coordinator token
        self.coordinators = set()  # session ids of the live coordinator tokens

    def on_coordinator_token(self, sample):
        zid = str(sample.key_expr).rsplit("/", 1)[-1]
        with self.lock:
            if sample.kind == zenoh.SampleKind.DELETE:
                self.coordinators.discard(zid)
            else:
                self.coordinators.add(zid)

    def _trusted(self, msg):
        """Whether the message names a live coordinator (call with the lock held)."""
        if msg.get("coordinator") in self.coordinators:
            return True
        self.untrusted += 1
        return False

    def on_heartbeat(self, sample):
        if sample.encoding != zenoh.Encoding.APPLICATION_JSON:
            return  # the bincode copy, for Rust agents
        msg = self._decode(sample)
        if msg is None:
            return
        with self.lock:
            if not self._trusted(msg):
                return
            self.tick = msg["tick"] if self.tick is None else max(self.tick, msg["tick"])

    def on_plan(self, sample):
        msg = self._decode(sample)
        if msg is None:
            return
        with self.lock:
            if not self._trusted(msg):
                return
            if self.epoch is None or msg["epoch"] > self.epoch:
                self.epoch, self.plans = msg["epoch"], {}
            if msg["epoch"] == self.epoch:
                self.plans[msg["window"]] = msg

    def _decode(self, sample):
        try:
            msg = json.loads(sample.payload.to_bytes())
        except ValueError:
            msg = None
        if not isinstance(msg, dict) or msg.get("v") != WIRE_VERSION:
            self.dropped += 1
            return None
        return msg

    def cell_at(self, tick):
        """The planned cell at `tick` and its window, from the newest plan that covers it."""
        with self.lock:
            for window in sorted(self.plans, reverse=True):
                plan = self.plans[window]
                i = tick - plan["start_tick"]
                if 0 <= i < len(plan["path"]):
                    return plan["path"][i], window
        return None, None


def main():
    args = parse_args()
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    prefix = f"qfleet/{args.fleet}"
    robot = Robot()
    pos, window = list(args.start), None
    with zenoh.open(conf) as session:
        state_key = f"{prefix}/robot/{args.robot}/state"
        zid = str(session.info.zid())
        # Keep every declared entity referenced: dropping one undeclares it (the token would
        # vanish and the coordinator would take the robot for dead).
        declared = [
            session.liveliness().declare_subscriber(
                f"{prefix}/coordinator/alive/*", robot.on_coordinator_token, history=True),
            session.declare_subscriber(f"{prefix}/coordinator/heartbeat", robot.on_heartbeat),
            session.declare_subscriber(f"{prefix}/robot/{args.robot}/plan", robot.on_plan),
            session.liveliness().declare_token(f"{prefix}/alive/robot/{args.robot}/{zid}"),
        ]
        publisher = session.declare_publisher(state_key, encoding=zenoh.Encoding.APPLICATION_JSON)

        def publish(tick, mode):
            state = {"v": WIRE_VERSION, "robot": args.robot, "tick": tick, "pos": pos,
                     "goal": args.goal, "mode": mode, "plan_window": window, "agent": zid}
            publisher.put(json.dumps(state))

        deadline = time.monotonic() + args.timeout_s
        last_tick, arrived_ticks, steps = None, 0, 0
        while time.monotonic() < deadline:
            tick = robot.tick
            if tick is None:
                # Before the clock runs: announce the robot once a tick, so the coordinator starts.
                publish(0, "centralized")
                time.sleep(args.tick_ms / 1000)
                continue
            if last_tick is not None and tick <= last_tick:
                time.sleep(0.005)
                continue
            last_tick = tick
            planned, planned_window = robot.cell_at(tick)
            if planned is not None:
                if planned != pos:
                    steps += 1
                pos, window = planned, planned_window
            mode = "arrived" if pos == args.goal else "centralized"
            publish(tick, mode)
            arrived_ticks = arrived_ticks + 1 if mode == "arrived" else 0
            if arrived_ticks >= 5:
                print(f"robot {args.robot} arrived at {pos} by tick {tick} after {steps} moves "
                      f"({robot.dropped} messages dropped, {robot.untrusted} untrusted)", flush=True)
                return 0
        print(f"robot {args.robot} did not arrive within {args.timeout_s} s: at {pos}, "
              f"clock tick {robot.tick}, {len(robot.plans)} plans", file=sys.stderr, flush=True)
        return 1


if __name__ == "__main__":
    sys.exit(main())
