"""benches/README.md: the paper's findings reproduced (results/paper/paper.json)."""

import re
import statistics

from .common import ResultError, cpu_name, f, table


PAPER_SHORT = {"6": "samples per leaf", "7": "class weighting", "8": "training-set size",
               "9": "pre-segmented labels", "11": "pre-segmented joints"}


def paper_figure(v):
    m = re.match(r"Fig\. (\d+)", v.text("figure"))
    if not m or m.group(1) not in PAPER_SHORT:
        raise ResultError(f"{v.file}: '{v.path}.figure' is {v.text('figure')!r}, a figure tables.py does not know")
    return m.group(1)


def paper_summary(paper):
    vs = list(paper["verdicts"])
    agree = [PAPER_SHORT[paper_figure(v)] for v in vs if v["agrees"] is True]
    parts = [f"{len(agree)} of {len(vs)} agree" + (f" ({', '.join(agree)})" if agree else "")]
    f8, f11 = paper["fig8"], paper["fig11"]
    for v in vs:
        fig = paper_figure(v)
        if v["agrees"] is True:
            continue
        if fig == "8":
            gain = f8.num("f1_gain_per_doubling_last")
            parts.append(f"{'still gaining' if gain > 0.01 else 'no longer gaining'} at "
                         f"{f8['sizes'].num(-1)} images")
        elif fig == "11":
            pre, bg = map_at(f11["map_curve_presegmented"], 0.05), map_at(f11["map_curve_with_background"], 0.05)
            parts.append(f"pre-segmented depth finds the joints {'better' if pre > bg else 'worse'} "
                         f"(mAP@0.05 {f(pre, 2)} vs {f(bg, 2)})")
        else:
            parts.append(f"{PAPER_SHORT[fig]}: {v.text('verdict')}")
    return "; ".join(parts)


def map_at(curve, threshold):
    for point in curve:
        if abs(point.num(0) - threshold) < 1e-9:
            return point.num(1)
    raise ResultError(f"{curve.file}: '{curve.path}' has no point at {threshold} m")


def paper_table(R):
    p = R("paper/paper.json")
    plan, m = p["plan"], p["machine"]
    steps = list(p["steps"])
    peak = max(s.num("max_rss_mb") for s in steps)
    peak_step = next(s.text("name") for s in steps if s.num("max_rss_mb") == peak)
    size = re.search(r"_n(\d+)_", peak_step)
    peak_what = f" (the {size.group(1)}-image forest)" if size and peak_step.startswith("train_") else ""
    verdicts = {paper_figure(v): v for v in p["verdicts"]}
    for fig in ["6", "7", "8", "9", "11"]:
        if fig not in verdicts:
            raise ResultError(f"{p.file}: no verdict for Fig. {fig} in 'verdicts'")

    def said(fig):
        return verdicts[fig].text("verdict")

    f6, f7, f8, f9, f11 = p["fig6"], p["fig7"], p["fig8"], p["fig9"], p["fig11"]
    sizes6, f1s6 = list(f6["leaf_sizes"]), list(f6["mean_f1"])
    chosen = f6.num("chosen")
    if chosen not in sizes6 or 15 not in sizes6:
        raise ResultError(f"{p.file}: 'fig6.leaf_sizes' lacks the chosen size {chosen} or the paper's 15")
    pre9, bg9 = list(f9["presegmented"]), list(f9["with_background"])
    better9 = sum(1 for a, b in zip(pre9, bg9) if a > b)
    pre11, bg11 = map_at(f11["map_curve_presegmented"], 0.05), map_at(f11["map_curve_with_background"], 0.05)
    sizes8 = list(f8["sizes"])
    fig8_note = ""
    if said("8") != "agrees" and f8.num("f1_gain_per_doubling_last") > 0.01:
        fig8_note = f", still rising at {sizes8[-1]}"
    rows = [
        ["Fig. 6, samples per leaf",
         f"best {chosen} (validation F1 {f(f1s6[sizes6.index(chosen)], 3)}); 15 gives {f(f1s6[sizes6.index(15)], 3)}",
         f"15, by grid search: {said('6')}"],
        ["Fig. 7, class weighting",
         f"{f7.num('gain_small'):+.3f} F1 on the {len(f7['small_parts'])} smallest parts, "
         f"{f7.num('gain_large'):+.3f} on the {len(f7['parts']) - len(f7['small_parts'])} largest",
         f"helps the small parts: {said('7')}"],
        ["Fig. 8, training images",
         f"mean F1 {' / '.join(f(v, 3) for v in f8['mean_f1'])} at {' / '.join(str(s) for s in sizes8)}",
         f"little gain beyond a few thousand: {said('8')}{fig8_note}"],
        ["Fig. 9, pre-segmented depth",
         f"mean F1 {f(statistics.mean(pre9), 3)} against {f(statistics.mean(bg9), 3)}, better on {better9} of {len(pre9)} parts",
         f"labels better: {said('9')}"],
        ["Fig. 11, joints",
         f"mAP@0.05 {f(pre11, 3)} pre-segmented against {f(bg11, 3)}",
         f"about as well: {said('11')}" + (f" ({pre11 - bg11:+.3f})" if said("11") != "agrees" else "")],
    ]
    return (f"The full run on {cpu_name(m.text('cpu'))} ({m.num('cores')} cores, {p.text('date_utc')[:10]}): "
            f"{p.num('total_step_s') / 60:.1f} min for its {len(steps)} steps, peak memory "
            f"{peak / 1000:.1f} GB{peak_what}. Forests of {plan.num('trees')} trees, depth "
            f"{plan.num('max_depth')}, the paper's inference, {plan.num('test_frames')} test frames:\n\n"
            + table(["figure", "ours", "the paper's finding"], rows))
