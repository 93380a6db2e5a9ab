"""The child of ``lira_hw.handshake.why``: one client session to an endpoint, zenoh's debug log on stdout.

``python -m lira_hw.handshake_child ENDPOINT KEYS_JSON`` prints ``OPEN OK`` when the session opens.
"""

from __future__ import annotations

import json
import sys
from typing import Any

import zenoh

from lira_hw import bus as bus_mod
from lira_hw import config as config_mod


def _main() -> None:
    """The child: a client session to ``argv[1]`` with the keys of ``argv[2]``, zenoh's log on stdout."""
    endpoint, keys = sys.argv[1], json.loads(sys.argv[2])
    sets = [f"bus.{k}={v}" for k, v in keys.items()] + [f"bus.connect=[{json.dumps(endpoint)}]"]
    config = config_mod.load(None, sets)
    zenoh.init_log_from_env_or("debug")
    place = bus_mod.places(config)[0]
    try:
        session: Any = zenoh.open(bus_mod.zenoh_config(config, place))
    except zenoh.ZError:
        return
    session.close()
    print("OPEN OK", flush=True)


if __name__ == "__main__":
    _main()
