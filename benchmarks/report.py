"""What every benchmark script shares: the machine it ran on and how it reports (JSON on stdout, and to
``--out FILE`` when given)."""

import importlib.metadata
import json
import os
import platform
import sys
import time


def machine() -> dict:
    """The machine and software a result comes from, and when (UTC); the jax devices where the script
    has imported jax (a script that only starts other processes does not start a backend for this)."""
    out = {
        "platform": platform.platform(),
        "processor": platform.processor(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "jax": importlib.metadata.version("jax"),
        "jaxlib": importlib.metadata.version("jaxlib"),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }
    if "jax" in sys.modules:
        out["devices"] = [str(d) for d in sys.modules["jax"].devices()]
    return out


def emit(result: dict, out: str | None) -> None:
    """Print ``result`` as indented JSON and write it to ``out`` if given."""
    text = json.dumps(result, indent=2)
    print(text)
    if out:
        with open(out, "w") as f:
            f.write(text + "\n")
