#!/usr/bin/env python3
"""Writes the result tables of README.md and benches/README.md from benches/results/*.json.

Every such table sits in a block between two marker lines, which stay:

    <!-- table:NAME -->
    (written by this script)
    <!-- /table:NAME -->

and NAME is one of the generators in BLOCKS below, each of which reads one or a few result files
and returns the block's Markdown (the table, and where useful a sentence quoting its figures).
The generators are in benches/tables/, a module per group of results (tables/common.py: the
result files' reader and the formatting they share).

Usage:
    python3 benches/tables.py            rewrite every block in place
    python3 benches/tables.py --check    exit 1, with a diff, if any block is not what the results
                                         give (or a marker names no generator, or a generator's
                                         block is missing); exit 0 otherwise
    --results DIR                        read the result files from DIR instead of benches/results

Standard library only (Python 3.11).
"""

import argparse
import difflib
import os
import re
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "benches", "results")
OPEN = re.compile(r"^<!-- table:([A-Za-z0-9_-]+) -->$")
CLOSE = re.compile(r"^<!-- /table:([A-Za-z0-9_-]+) -->$")

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # the generators: benches/tables/
from tables.common import ResultError, Results, bold, cpu_name, f, ms, table, thousands, utc_date, verdict  # noqa: E402
from tables.readme import what_it_reaches  # noqa: E402
from tables.paper import paper_table  # noqa: E402
from tables.render import render_accuracy, render_kernels, render_speed  # noqa: E402
from tables.forest import inference_speed, panda_eval, shipped_forest, sklearn  # noqa: E402
from tables.precision import (occluded_summary, panda_camera, precision_joints, precision_sequences,  # noqa: E402
                              precision_summary)
from tables.pipeline import pipeline  # noqa: E402
from tables.transport import transport  # noqa: E402
from tables.robustness import fuzz, soak  # noqa: E402


# ---------------------------------------------------------------------------------------------
# benches/README.md: live on a ROS 2 graph


def dds(R):
    d = R("dds.json")
    fg, goals, st = d["figures"], d["goals"], d["setup"]
    hop, e2e, shm = fg["dds_hop_ms"], fg["end_to_end_ms"], fg["shm_capture_time_to_pose_ms"]
    g_hop, g_e2e, g_lost = goals["dds_hop_p99_ms"], goals["end_to_end_p99_over_shm_ms"], goals["images_lost"]

    def row(label, key, strong=False):
        s = fg[key]
        return [label, ms(s.num("p50")), bold(ms(s.num("p99")), strong), ms(s.num("max"))]

    rows = [
        row("**DDS hop**: the peer's write of the image to the capture stage's publish of its frame into "
            "shared memory", "dds_hop_ms", True),
        row("the same hop from the return of the peer's write", "dds_hop_from_write_return_ms"),
        row("the same hop from the image's stamp (the frame's send began: 5 joint readings and the camera "
            "info go first)", "dds_hop_from_stamp_ms"),
        row("**end to end**: the image's stamp to its `/armpose/joint_states` at the peer", "end_to_end_ms", True),
        row("**the shared-memory path**: the frame's capture time (the image's stamp) to the kinematics "
            "stage's publish", "shm_capture_time_to_pose_ms", True),
        row("of which the pipeline alone: the capture stage's publish to the kinematics stage's",
            "shm_capture_publish_to_pose_ms"),
        row("the bridge's hop: the kinematics stage's publish to the peer's receipt", "bridge_hop_ms"),
    ]
    cs = fg.get("capture_status")
    why = ("" if cs is None else
           f" (the capture stage counted {cs.num('replaced_by_a_newer_frame')} replaced by a newer image before "
           f"they were published, {cs.num('images_that_made_no_frame')} that made no frame)")
    sk = fg["skipped_in_shared_memory"]
    late, n_late = fg["bridge_hop_of_those_ms"], fg.num("poses_after_the_next_image")
    late_text = ("No pose was published after the next image's write had begun." if not n_late else
                 f"{n_late} poses were published after the next image's write had begun (their frame took "
                 f"longer than the camera's period, so the next frame's stages ran beside the bridge); the "
                 f"bridge's hop for those: p50 {ms(late.num('p50'))}, max {ms(late.num('max'))}.")
    load = list(d["load_before"])
    m = d["machine"]
    return (f"Machine: {cpu_name(m.text('cpu'))}, {m.num('cores')} cores; {utc_date(d.text('date_utc'))}; 1-minute "
            f"load {f(load[0], 2)} before the run; `net.core.rmem_max` {d.num('net_core_rmem_max') // 1024} KiB.\n\n"
            + table([f"{thousands(st.num('images'))} images, {st.text('image')} at {st.num('rate_hz'):g} Hz "
                     f"(latencies over {thousands(fg.num('latency_images'))}: the first {fg.num('warmup_s'):g} s "
                     f"left out)", "p50", "p99", "max"], rows)
            + f"\n\nImages sent {thousands(fg.num('images_sent'))}, frames the capture stage published "
            f"{thousands(fg.num('frames_published'))}: {fg.num('images_lost')} lost on loopback{why}. Poses the peer "
            f"received: {thousands(fg.num('poses_received_by_peer'))} (skipped by the stages c / v / k: "
            f"{sk.num('classify')} / {sk.num('vote')} / {sk.num('kinematics')}). The goals: DDS hop p99 at most "
            f"{ms(g_hop.num('goal'))}: {verdict(g_hop['met'])} ({ms(g_hop.num('measured'))}); end-to-end p99 within "
            f"{ms(g_e2e.num('goal'))} of the shared-memory path's: {verdict(g_e2e['met'])} ({ms(e2e.num('p99'))} "
            f"against {ms(shm.num('p99'))}: {g_e2e.num('measured'):+.1f} ms); {g_lost.num('goal')} images lost on "
            f"loopback: {verdict(g_lost['met'])} ({g_lost.num('measured')}). " + late_text)


# ---------------------------------------------------------------------------------------------

BLOCKS = {
    "what-it-reaches": ("README.md", what_it_reaches),
    "render-speed": ("benches/README.md", render_speed),
    "render-accuracy": ("benches/README.md", render_accuracy),
    "render-kernels": ("benches/README.md", render_kernels),
    "shipped-forest": ("benches/README.md", shipped_forest),
    "paper": ("benches/README.md", paper_table),
    "panda-eval": ("benches/README.md", panda_eval),
    "inference-speed": ("benches/README.md", inference_speed),
    "sklearn": ("benches/README.md", sklearn),
    "precision-sequences": ("benches/README.md", precision_sequences("precision.json")),
    "precision-summary": ("benches/README.md", precision_summary),
    "precision-joints": ("benches/README.md", precision_joints),
    "panda-camera": ("benches/README.md", panda_camera),
    "occluded-sequences": ("benches/README.md", precision_sequences("precision_occluded.json")),
    "occluded-summary": ("benches/README.md", occluded_summary),
    "pipeline": ("benches/README.md", pipeline),
    "transport": ("benches/README.md", transport),
    "dds": ("benches/README.md", dds),
    "fuzz": ("benches/README.md", fuzz),
    "soak": ("benches/README.md", soak),
}
FILES = ["README.md", "benches/README.md"]


def blocks_of(path, lines):
    """[(name, first content line, end line)] of a file's marked blocks; raises on bad markers."""
    out, open_at = [], None
    for i, line in enumerate(lines):
        o, c = OPEN.match(line), CLOSE.match(line)
        if o:
            if open_at is not None:
                raise ValueError(f"{path}:{i + 1}: table:{o.group(1)} opens inside table:{open_at[0]} "
                                 f"(opened on line {open_at[1] + 1})")
            open_at = (o.group(1), i)
        elif c:
            if open_at is None or open_at[0] != c.group(1):
                raise ValueError(f"{path}:{i + 1}: /table:{c.group(1)} closes "
                                 + (f"table:{open_at[0]}" if open_at else "no open block"))
            out.append((open_at[0], open_at[1] + 1, i))
            open_at = None
        elif line.lstrip().startswith(("<!-- table:", "<!-- /table:")):
            raise ValueError(f"{path}:{i + 1}: a marker must be a line of its own: {line.strip()!r}")
    if open_at is not None:
        raise ValueError(f"{path}:{open_at[1] + 1}: table:{open_at[0]} is never closed")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true",
                    help="rewrite nothing; exit 1 with a diff when a block is not what the results give")
    ap.add_argument("--results", default=RESULTS, help="the folder of result files (default benches/results)")
    args = ap.parse_args()
    R = Results(args.results)
    errors, differ, new_text = [], [], {}
    seen = {}
    for rel in FILES:
        path = os.path.join(ROOT, rel)
        with open(path) as fh:
            lines = fh.read().split("\n")
        try:
            found = blocks_of(rel, lines)
        except ValueError as e:
            errors.append(str(e))
            continue
        out, last = [], 0
        for name, start, end in found:
            out += lines[last:start]
            last = end
            if name not in BLOCKS:
                errors.append(f"{rel}:{start}: table:{name} names no generator (benches/tables.py knows: "
                              f"{', '.join(BLOCKS)})")
                out += lines[start:end]
                continue
            if BLOCKS[name][0] != rel:
                errors.append(f"{rel}:{start}: table:{name} belongs in {BLOCKS[name][0]}")
            if name in seen:
                errors.append(f"{rel}:{start}: table:{name} appears twice (also {seen[name]})")
            seen[name] = f"{rel}:{start}"
            try:
                body = ["", *BLOCKS[name][1](R).split("\n"), ""]
            except ResultError as e:
                errors.append(f"table:{name}: {e}")
                out += lines[start:end]
                continue
            old = lines[start:end]
            if old != body:
                differ.append(name)
                if args.check:
                    sys.stdout.writelines(difflib.unified_diff(
                        [l + "\n" for l in old], [l + "\n" for l in body],
                        f"{rel} (table:{name}, as written)", f"{rel} (table:{name}, from the results)", n=0))
            out += body
        out += lines[last:]
        new_text[rel] = "\n".join(out)
    for name, (rel, _) in BLOCKS.items():
        if name not in seen:
            errors.append(f"{rel}: no block table:{name} (add '<!-- table:{name} -->' and "
                          f"'<!-- /table:{name} -->' lines where it goes)")
    for e in errors:
        print(f"error: {e}", file=sys.stderr)
    if errors:
        return 1
    if args.check:
        if differ:
            print(f"{len(differ)} block(s) differ from benches/results: {', '.join(differ)}; "
                  f"run `python3 benches/tables.py`", file=sys.stderr)
            return 1
        return 0
    for rel, text in new_text.items():
        path = os.path.join(ROOT, rel)
        with open(path) as fh:
            if fh.read() == text:
                continue
        with open(path, "w") as fh:
            fh.write(text)
        names = [n for n in differ if BLOCKS[n][0] == rel]
        print(f"wrote {rel} ({', '.join(names)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
