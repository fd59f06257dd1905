"""The result files and the formatting the tables share."""

import json
import os
import re


METHODS = ["encoders", "votes", "dense", "tracked"]


class ResultError(Exception):
    """A result file that cannot give a block: missing, unreadable, or without a key."""


class Node:
    """A JSON object or array from a result file that names the file and key when one is missing."""

    def __init__(self, value, file, path=""):
        self.value, self.file, self.path = value, file, path

    def _key(self, key):
        return f"{self.path}[{key}]" if isinstance(key, int) else (
            f"{self.path}.{key}" if self.path else str(key))

    def _wrap(self, value, key):
        if isinstance(value, (dict, list)):
            return Node(value, self.file, self._key(key))
        return value

    def has(self, key):
        v = self.value
        return key in v if isinstance(v, dict) else isinstance(key, int) and -len(v) <= key < len(v)

    def __getitem__(self, key):
        if not self.has(key):
            raise ResultError(f"{self.file}: no key '{self._key(key)}'")
        return self._wrap(self.value[key], key)

    def get(self, key, default=None):
        return self[key] if self.has(key) else default

    def num(self, key):
        """A number (an int or a float, never null) at `key`."""
        v = self[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ResultError(f"{self.file}: '{self._key(key)}' is {json.dumps(v)}, not a number")
        return v

    def text(self, key):
        v = self[key]
        if not isinstance(v, str):
            raise ResultError(f"{self.file}: '{self._key(key)}' is {json.dumps(v)}, not a string")
        return v

    def keys(self):
        if not isinstance(self.value, dict):
            raise ResultError(f"{self.file}: '{self.path}' is not an object")
        return list(self.value)

    def __iter__(self):
        if isinstance(self.value, list):
            return (self._wrap(v, i) for i, v in enumerate(self.value))
        return iter(self.keys())

    def __len__(self):
        return len(self.value)


class Results:
    """The result files, each read once."""

    def __init__(self, folder):
        self.folder, self.cache = folder, {}

    def __call__(self, name):
        if name not in self.cache:
            path = os.path.join(self.folder, name)
            try:
                with open(path) as f:
                    self.cache[name] = Node(json.load(f), f"benches/results/{name}")
            except FileNotFoundError:
                raise ResultError(f"benches/results/{name}: no such file") from None
            except (OSError, ValueError) as e:
                raise ResultError(f"benches/results/{name}: cannot read it: {e}") from None
        return self.cache[name]


def f(v, p):
    return f"{v:.{p}f}"


def thousands(n):
    return f"{n:,}".replace(",", " ")


def ms(v, p=None):
    """Milliseconds as the tables write them: 3 significant places at most, two decimals below 1."""
    if p is None:
        p = 0 if v >= 100 else (1 if v >= 1 else 2)
    return f"{f(v, p)} ms"


def us(v):
    return f"{f(v, 0 if v >= 100 else 1)} us"


def cpu_name(cpu):
    return cpu.replace("(R)", "").replace("(TM)", "").strip()


def bold(s, on=True):
    return f"**{s}**" if on else s


def verdict(met):
    return "met" if met else "**not met**"


def pct(v):
    s = f"{v:+.1f} %"
    return "0.0 %" if s in ("+0.0 %", "-0.0 %") else s


def span(values, p):
    lo, hi = f(min(values), p), f(max(values), p)
    return lo if lo == hi else f"{lo}-{hi}"


def table(header, rows):
    line = lambda cells: "|" + "|".join(f" {c} " if c else " " for c in cells) + "|"
    return "\n".join([line(header), "|" + "---|" * len(header)] + [line(r) for r in rows])


def utc_date(stamp):
    """'2026-12-14T05:27:55.36Z' -> '2026-12-14 05:27 UTC'."""
    m = re.match(r"(\d{4}-\d\d-\d\d)[T ](\d\d:\d\d)", stamp)
    return f"{m.group(1)} {m.group(2)} UTC" if m else stamp


def machine_line(m, date=None):
    s = f"Machine: {cpu_name(m.text('cpu'))}, {m.num('cores')} cores"
    return s + (f"; {date}." if date else ".")
