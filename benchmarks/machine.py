"""What machine a benchmark ran on (shared by the benchmark scripts)."""

import platform
import re


def cpu_model() -> str:
    """The CPU's model name (from /proc/cpuinfo where there is one)."""
    try:
        with open("/proc/cpuinfo") as fh:
            m = re.search(r"model name\s*:\s*(.*)", fh.read())
    except OSError:
        m = None
    return m.group(1).strip() if m else (platform.processor() or "?")
