"""Ray at the edges: start or join a Ray instance, keeping a local one on loopback.

A plain local ``ray.init()`` registers the node under the machine's non-loopback address and
starts the dashboard; here a local instance binds to a loopback address (``TAKEAD_NODE_IP``,
default 127.0.0.2, which Ray keeps as given, unlike 127.0.0.1) and the dashboard, when asked
for, to 127.0.0.1 only. With an address (``auto`` or ``ray://…``) we join that cluster as is.
"""

from __future__ import annotations

import logging
import os
import socket
import sys
from pathlib import Path

from takead.errors import InputError

_started_here = False  # whether this process started the Ray instance it is connected to


def local_instance() -> bool:
    """Whether the connected Ray instance is one :func:`init_ray` started in this process (a fixed
    set of CPUs no autoscaler adds to), not a cluster it joined."""
    import ray  # lazy: as in init_ray

    return _started_here and ray.is_initialized()


PROBE_TIMEOUT = 3.0  # [s] to open a TCP connection to a cluster's address before Ray tries (and retries)


def resolve_address(address: str, temp_dir: str | None = None) -> str:
    """The cluster ``address`` names, checked before Ray tries it: ``auto`` is ``RAY_ADDRESS`` or the
    cluster ``ray start`` started on this node (never any other Ray instance found running here,
    as Ray's own ``auto`` would take: another user's job); a ``HOST:PORT`` must accept a connection
    within :data:`PROBE_TIMEOUT` (Ray would retry for minutes). ``ray://`` addresses go as they are."""
    from ray._private.services import find_bootstrap_address  # lazy: as in init_ray

    given = address
    if address == "auto":
        env = os.environ.get("RAY_ADDRESS", "")
        address = env if env not in ("", "auto") else find_bootstrap_address(temp_dir)
        if not address:
            raise InputError("--address auto: no Ray cluster was started on this node (`ray start --head`, or "
                             "deploy/README.md); name one with --address HOST:PORT or RAY_ADDRESS")
    if address.startswith("ray://"):
        return address
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise InputError(f"--address {given}: not HOST:PORT, auto or ray://…")
    try:
        socket.create_connection((host, int(port)), timeout=PROBE_TIMEOUT).close()
    except OSError as exc:
        raise InputError(f"--address {given}: no Ray cluster answers at {address} ({exc.strerror or exc}); "
                         "is it running? (`ray status` there)") from None
    return address


def plain_worker_lines(stream=None) -> None:
    """Worker lines Ray forwards to a file or a pipe come as plain lines: no colour codes and no
    ``(name pid=…)`` prefix. Ray reads both settings when it is imported (call this first); a terminal
    keeps Ray's own (the prefix says which worker spoke), and so does a setting the user made."""
    stream = sys.stderr if stream is None else stream
    if not stream.isatty():
        os.environ.setdefault("RAY_COLOR_PREFIX", "0")
        os.environ.setdefault("RAY_DISABLE_WORKER_LOG_PREFIX", "1")


INSTALLED = str(Path(__file__).resolve().parents[3])
"""Where ``takead`` is installed (site-packages, or the checkout of an editable install)."""
PACKAGES = ("takead",)  # the one package an install puts in site-packages (pyproject.toml)


def installed_first(root: str):
    """A Ray worker setup hook: the workers import :data:`PACKAGES` from ``root``, where they are
    installed, even though Ray puts the driver's working directory first on every worker's
    ``sys.path`` (a folder named ``takead/`` where the user happens to be would otherwise shadow
    it). Every other import is left as it is, so a user's own module there (``--policy
    mymodule:factory``) still imports. Local function and class: Ray ships them by value, so the
    hook itself imports nothing a folder there could shadow."""

    def import_installed_packages() -> None:
        import importlib.machinery
        import sys

        class Installed:
            @staticmethod
            def find_spec(name, path=None, target=None):
                return importlib.machinery.PathFinder.find_spec(name, [root]) if name in PACKAGES else None

        sys.meta_path.insert(0, Installed)

    return import_installed_packages


def init_ray(address: str | None = None, num_cpus: int | None = None, dashboard: bool = False) -> None:
    """Start a local Ray instance on loopback with ``num_cpus`` logical CPUs, or join ``address`` /
    ``RAY_ADDRESS``; nothing if Ray is already initialised (the first call's size stays)."""
    global _started_here
    import ray  # lazy: the in-process path (RoundLoop on LocalServices) never loads Ray

    address = address or os.environ.get("RAY_ADDRESS")
    if address and not (address == "auto" and ray.is_initialized()):  # an address that names a cluster is
        address = resolve_address(address)  # checked even when Ray is up in this process (auto: that one)
    if ray.is_initialized():
        return
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    _started_here = not address
    if address:  # join a cluster; TAKEAD_NODE_IP names this machine's node when it has several addresses
        ip = os.environ.get("TAKEAD_NODE_IP")
        ray.init(address=address, log_to_driver=True, **({"_node_ip_address": ip} if ip else {}))
        return
    # Ray warns at every start of a local instance that it turned token authentication on (its
    # default, which we keep); README says so once ("Ray's token authentication")
    logging.getLogger("ray._private.authentication.authentication_token_setup").setLevel(logging.ERROR)
    port = os.environ.get("TAKEAD_METRICS_PORT")  # Prometheus endpoint of this node's Ray metrics
    ray.init(
        runtime_env={"worker_process_setup_hook": installed_first(INSTALLED)},
        num_cpus=num_cpus,
        _metrics_export_port=int(port) if port else None,
        _node_ip_address=os.environ.get("TAKEAD_NODE_IP", "127.0.0.2"),
        include_dashboard=dashboard,
        dashboard_host="127.0.0.1",
        log_to_driver=True,
    )
