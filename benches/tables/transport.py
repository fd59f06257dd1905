"""benches/README.md: the transport between stages (transport.json)."""

from .common import ResultError, bold, cpu_name, table, us, utc_date, verdict


TRANSPORT_ROWS = [
    ("iceoryx2, polling receiver", "iceoryx2", "poll", False, False, False, True),
    ("iceoryx2, polling receiver, sender and receiver pinned to their cores", "iceoryx2", "poll", True, False, False, False),
    ("Unix socket + bincode, polling receiver", "UDS+bincode", "poll", False, False, False, False),
    None,  # the ratio row
    ("iceoryx2, receiver asleep on a listener", "iceoryx2", "listener", False, False, False, False),
    ("iceoryx2, receiver asleep in a WaitSet", "iceoryx2", "waitset", False, False, False, False),
    ("iceoryx2, spin before block, sender and receiver pinned to their cores", "iceoryx2", "spin+block", True, False, False, False),
    ("iceoryx2, listener, idle CPUs held polling (PM QoS 0 us)", "iceoryx2", "listener", False, True, False, False),
    ("iceoryx2, WaitSet, idle CPUs held polling (PM QoS 0 us)", "iceoryx2", "waitset", False, True, False, False),
    ("iceoryx2, listener, CPUs held polling, both sides SCHED_FIFO 10", "iceoryx2", "listener", False, True, True, "p99"),
    ("iceoryx2, WaitSet, CPUs held polling, both sides SCHED_FIFO 10 (the stages' set-up)", "iceoryx2", "waitset", False, True, True, "p99"),
    ("Unix socket, blocking read", "UDS+bincode", "blocking read", False, False, False, False),
]


def transport(R):
    t = R("transport.json")
    frame = [r for r in t["results"] if r.num("bytes") == 614400]

    def find(transport_, mode, pinned, awake, rt):
        for r in frame:
            if (r.text("transport"), r.text("mode"), r["pinned"], r["cpus_awake"], r["realtime"]) == (
                    transport_, mode, pinned, awake, rt):
                return r
        raise ResultError(f"{t.file}: no 614400-byte result for {transport_} {mode} (pinned {pinned}, "
                          f"cpus_awake {awake}, realtime {rt}) in 'results'")

    v = t["verdict"]["poll_614k"]
    rows, found = [], {}
    for spec in TRANSPORT_ROWS:
        if spec is None:
            rows.append(["ratio (unpinned)", f"{v.num('ratio_p50'):.0f}x", f"{v.num('ratio_p99'):.0f}x"])
            continue
        label, tr, mode, pinned, awake, rt, strong = spec
        r = find(tr, mode, pinned, awake, rt)
        found[label] = r
        rows.append([label, bold(us(r.num("p50_us")), strong is True), bold(us(r.num("p99_us")), bool(strong))])
    m = t["machine"]
    poll = found["iceoryx2, polling receiver"]
    pinned = found["iceoryx2, polling receiver, sender and receiver pinned to their cores"]
    ws = found["iceoryx2, WaitSet, CPUs held polling, both sides SCHED_FIFO 10 (the stages' set-up)"]
    lo, hi = sorted([v.num("ratio_p50"), v.num("ratio_p99")])
    return (f"Machine: {cpu_name(m.text('cpu_model'))}, {m.num('nproc')} CPUs, kernel {m.text('kernel')}; "
            f"{utc_date(t.text('date_utc'))}.\n\n"
            + table(["614 400 B (one 640 x 480 depth frame)", "p50", "p99"], rows)
            + f"\n\nPolling, iceoryx2 is {lo:.0f}-{hi:.0f}x faster than the copy (goal 20x: "
            f"{verdict(lo >= 20)}); against the 10 us p99 goal it reaches {us(pinned.num('p99_us'))} pinned "
            f"and {us(poll.num('p99_us'))} unpinned. Woken by an event, in the set-up the stages run in "
            f"(idle CPUs held polling and real-time scheduling) the p99 to a WaitSet is {us(ws.num('p99_us'))}: "
            f"the 50 us goal is {verdict(ws.num('p99_us') <= 50)}.")
