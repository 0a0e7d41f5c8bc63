"""Which machine a benchmark ran on, in one line: timings compare only on the same host.

Printed first by the benchmarks that report numbers for the README (``bench_simd.py``,
``bench_memory.py``, ``bench_end_to_end.py``): the project's VM has moved between CPU generations
(AMD Zen 3 with AVX2, Zen 5 with AVX-512), and the lane kernel's ns per agent-step differ by 2×.
"""

from __future__ import annotations

import os
import platform


def host_line() -> str:
    """``host: <CPU model> (family F model M), C cores, AVX2/AVX-512, G GiB`` (what Linux tells; else platform)."""
    info: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                info.setdefault(key.strip(), value.strip())
    except OSError:
        return f"host: {platform.processor() or platform.machine()}, {os.cpu_count()} cores"
    flags = info.get("flags", "").split()
    simd = "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else "no AVX2"
    mem = ""
    try:
        with open("/proc/meminfo") as f:
            kb = int(next(line for line in f if line.startswith("MemTotal")).split()[1])
        mem = f", {kb / 2**20:.0f} GiB"
    except (OSError, StopIteration, ValueError):
        pass
    model = info.get("model name", platform.machine())
    fam = f" (family {info.get('cpu family', '?')} model {info.get('model', '?')})"
    return f"host: {model}{fam}, {os.cpu_count()} cores, {simd}{mem}"


if __name__ == "__main__":
    print(host_line())
