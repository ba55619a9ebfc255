"""What every benchmark script shares: the machine it ran on and how it reports (JSON on stdout, and to
``--out FILE`` when given)."""

import json
import os
import platform


def machine() -> dict:
    return {"platform": platform.platform(), "cpu_count": os.cpu_count(), "python": platform.python_version()}


def emit(result: dict, out: str | None) -> None:
    """Print ``result`` as indented JSON and write it to ``out`` if given."""
    text = json.dumps(result, indent=2)
    print(text)
    if out:
        with open(out, "w") as f:
            f.write(text + "\n")
