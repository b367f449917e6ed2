"""The name under which a machine's benchmark results are kept: benchmarks/results/<name>/."""
import os
import platform
import re


def machine_name():
    """CPU model and core count as a slug, e.g. ``intel-xeon-processor-2cpu``."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1]
                    break
    except OSError:
        pass
    slug = re.sub(r"[^a-z0-9]+", "-", re.sub(r"\((r|tm)\)", "", model.lower())).strip("-")
    return f"{slug}-{os.cpu_count()}cpu"
