"""The browser viewer's server: a viser server holding one view per landscape (a 2-D
landscape's runs, ``viewer.landscape_view``; a MuJoCo task's, ``viewer.mujoco_view``), and who
may connect to it.

**Where it listens.** viser listens on every interface unless told otherwise (its default host is
0.0.0.0), so ``start`` always passes a host, 127.0.0.1 unless the user asks for another, and
prints one warning line when the address is reachable from other machines.

**Who may connect.** Anyone who can open a WebSocket to the viewer can drive it, and a loopback
address alone does not keep other web sites out: any page the user opens may open
``ws://127.0.0.1:8080`` (cross-site WebSocket hijacking: browsers send the page's ``Origin`` but
let the server decide), and a site whose name the attacker re-points at 127.0.0.1 is, to the
browser, same-origin with itself (DNS rebinding: the request's ``Host`` is the attacker's name).
So, as Jupyter does, every request (HTTP and WebSocket) must name the viewer in ``Host``, and a
WebSocket upgrade must come with no ``Origin`` (a program, not a page: browsers always send one)
or with the viewer's own; others get 403 (``Admission``). On loopback, the viewer's names are
its address, localhost, 127.0.0.1 and [::1], with its port; on one interface, that address (or
the name given as ``--host``); on every interface (0.0.0.0, ::), any ``Host``, since which names
reach the machine is not known, but the ``Origin`` must still be the ``Host`` the request came
with (same-origin). viser 1.1 has no hook for this: it hands its own ``process_request`` to
websockets' ``serve``, so ``start`` wraps that one call (``_guard_viser_servers``), and refuses
to start when the wrap did not happen (another viser) rather than run unguarded.

**Ports.** viser tries the next port on any error, 1000 times, and then waits for ever, so an
address that cannot be bound (8.8.8.8) hung, and a busy port was skipped without a word.
``start`` binds the address itself first: an address it cannot bind is one ``ViewerError``; a
busy port moves to the next free one of ``PORTS_TRIED`` (as Jupyter does), saying which port was
taken and which one is used, and an error when all are taken.
"""

from __future__ import annotations

import errno
import ipaddress
import socket
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from http import HTTPStatus
from urllib.parse import urlsplit

from sigmascope.landscapes.base import LandscapeError
from sigmascope.landscapes.registry import for_record
from sigmascope.optimizers.records import RunRecord
from sigmascope.util.extras import require
from sigmascope.util.names import UnknownNameError
from sigmascope.viewer.landscape_view import LandscapeView
from sigmascope.viewer.mujoco_view import MujocoView

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8080
PORTS_TRIED = 20  # the asked port and the next 19 when it is busy (Jupyter tries 50)
LOOPBACK_NAMES = frozenset({"localhost", "127.0.0.1", "::1"})


class ViewerError(ValueError):
    """Runs the viewer cannot show, or an address or port it cannot listen on (the command line
    reports it in one line and exits 2)."""


def start(host: str = DEFAULT_HOST, port: int = DEFAULT_PORT):
    """A viser server bound to ``host`` (port 0: any free port), z up, quiet, that only its own
    pages and programs may talk to (see the module's docstring). ``ViewerError`` when ``host``
    cannot be bound or every port tried is taken; a warning line on stderr when other machines
    can reach it, and when the asked port was taken."""
    require("viewer")
    import viser

    admission, free = _bindable(host, port)
    if free != port:
        print(f"sigmascope: port {port} on {host} is taken; the viewer uses port {free}", file=sys.stderr, flush=True)
    with _STARTING:
        _guard_viser_servers()
        guard = _GUARDS[(host, free)] = _Guard(admission)
        try:
            server = viser.ViserServer(host=host, port=free, verbose=False)
        finally:
            del _GUARDS[(host, free)]
    if not guard.wrapped or (free and server.get_port() != free):
        server.stop()
        if guard.wrapped:
            raise ViewerError(f"port {free} on {host} was taken while the viewer started; start it again")
        raise ViewerError(f"viser {viser.__version__} started its server without sigmascope's Origin and Host "
                          "check (written for viser 1.1), so the viewer is not started")
    warning = admission.warning(server.get_port())
    if warning:
        print(warning, file=sys.stderr, flush=True)
    server.scene.set_up_direction("+z")
    return server


@dataclass(frozen=True)
class Admission:
    """Which requests a viewer listening on ``bind`` answers (the module's docstring says why):
    ``Host`` must be one of ``names`` (any, when ``anywhere``) with the port the request came
    in on, and a WebSocket upgrade's ``Origin``, when there is one, must be that ``Host`` or
    another of ``names``."""

    bind: str
    names: frozenset[str]  # host names and addresses, lower case, IPv6 without brackets
    anywhere: bool  # bound to every interface: any Host
    loopback: bool  # reachable from this machine only

    @classmethod
    def of(cls, bind: str, addresses: Sequence[str] | None = None) -> Admission:
        """The admission of ``bind``, whose addresses (as ``getaddrinfo`` gives them) are
        ``addresses``, resolved here when not given."""
        if addresses is None:
            addresses = [info[4][0] for info in _resolve(bind, 0)]
        ips = [ipaddress.ip_address(address.split("%")[0]) for address in addresses]
        loopback = bool(ips) and all(ip.is_loopback for ip in ips)
        names = {_name(bind), *(str(ip) for ip in ips)} | (LOOPBACK_NAMES if loopback else set())
        return cls(bind, frozenset(names - {""}), any(ip.is_unspecified for ip in ips), loopback)

    def warning(self, port: int) -> str | None:
        """The line to print when other machines can reach the viewer, else None."""
        if self.loopback:
            return None
        return (f"sigmascope: warning: the viewer on {self.bind or '0.0.0.0'}:{port} is visible to your network: "
                "anyone who can reach this machine can watch and drive it (--host 127.0.0.1 keeps it to this machine)")

    def refusal(self, headers, port: int) -> str | None:
        """Why a request with these headers, come in on ``port``, is refused, or None."""
        hosts = headers.get_all("Host")
        host = _endpoint(hosts[0]) if len(hosts) == 1 else None
        if host is None or not self._accepts(host, port):
            return f"Host {', '.join(hosts) or '(none)'} is not this viewer's address"
        if "websocket" not in ",".join(headers.get_all("Upgrade")).lower():
            return None
        origins = headers.get_all("Origin")
        if not origins:
            return None  # not a browser's page: browsers always send an Origin with a WebSocket
        origin = _endpoint(origins[0], origin=True) if len(origins) == 1 else None
        if origin is None or not (origin == host or (not self.anywhere and self._accepts(origin, port))):
            return f"a page of {', '.join(origins)} may not use this viewer"
        return None

    def _accepts(self, endpoint: tuple[str, int], port: int) -> bool:
        name, its_port = endpoint
        return its_port == port and (self.anywhere or name in self.names)


def _name(host: str) -> str:
    """A host name or address as ``Admission.names`` holds it: lower case, an address in its
    canonical form."""
    host = host.strip("[]").lower()
    try:
        return str(ipaddress.ip_address(host))
    except ValueError:
        return host


def _endpoint(text: str, origin: bool = False) -> tuple[str, int] | None:
    """(name, port) of a ``Host`` header (``localhost:8080``, ``[::1]:8080``) or, with
    ``origin``, of an ``Origin`` (``http://localhost:8080``); None when it is not one."""
    try:
        parts = urlsplit(text if origin else f"//{text}")
        port = parts.port
    except ValueError:
        return None
    if origin and parts.scheme not in ("http", "https"):
        return None  # "null" (a sandboxed page, a file) and the like
    if not parts.hostname or parts.path or parts.query or parts.username is not None:
        return None
    return _name(parts.hostname), port or (443 if parts.scheme == "https" else 80)


def _resolve(host: str, port: int) -> list:
    """The addresses a server on ``host`` listens on, as asyncio's ``create_server`` finds them."""
    try:
        return list(dict.fromkeys(socket.getaddrinfo(host or None, port, socket.AF_UNSPEC, socket.SOCK_STREAM, 0,
                                                     socket.AI_PASSIVE)))
    except socket.gaierror as error:
        raise ViewerError(f"cannot listen on {host!r}: {error.strerror}") from None


def _bindable(host: str, port: int) -> tuple[Admission, int]:
    """``host``'s admission and the first port from ``port`` (of ``PORTS_TRIED``) that every
    address of ``host`` can listen on, found by listening there, as viser will, and letting go."""
    infos = _resolve(host, port)
    admission = Admission.of(host, [info[4][0] for info in infos])
    last = port if port == 0 else min(port + PORTS_TRIED - 1, 65535)
    for candidate in range(port, last + 1):
        sockets = []
        try:
            for family, kind, proto, _, address in infos:
                sockets.append(probe := socket.socket(family, kind, proto))
                probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio does
                if family == socket.AF_INET6:
                    probe.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)
                probe.bind((address[0], candidate, *address[2:]))
                probe.listen(1)
            return admission, candidate
        except OSError as error:
            if error.errno != errno.EADDRINUSE:
                raise ViewerError(_cannot_bind(host, candidate, error)) from None
        finally:
            for probe in sockets:
                probe.close()
    taken = f"port {port} is" if last == port else f"ports {port}-{last} are all"
    raise ViewerError(f"{taken} taken on {host}; choose another --port (0: any free one)")


def _cannot_bind(host: str, port: int, error: OSError) -> str:
    if error.errno == errno.EADDRNOTAVAIL:
        return (f"cannot listen on {host}: it is not an address of this machine ({error.strerror}); "
                "--host takes one of its addresses, such as 127.0.0.1")
    if error.errno == errno.EACCES and 0 < port < 1024:
        return f"cannot listen on {host}:{port}: {error.strerror} (ports below 1024 need privileges)"
    return f"cannot listen on {host}:{port}: {error.strerror or error}"


@dataclass
class _Guard:
    """The admission of one server being started, and whether viser's ``serve`` got it."""

    admission: Admission
    wrapped: bool = False

    def wrap(self, process_request):
        """viser's ``process_request`` (its HTTP server) behind the admission check."""
        self.wrapped = True
        admission = self.admission

        def checked(connection, request):
            refusal = admission.refusal(request.headers, connection.local_address[1])
            if refusal is not None:
                return connection.respond(HTTPStatus.FORBIDDEN, f"{refusal}\n")
            return None if process_request is None else process_request(connection, request)

        return checked


_GUARDS: dict[tuple[str, int], _Guard] = {}  # (host, port) of servers being started -> their guard
_STARTING = threading.Lock()


def _guard_viser_servers() -> None:
    """Make websockets' ``serve``, which viser calls from its own thread as
    ``websockets.asyncio.server.serve(handler, host, port, process_request=...)``, put the
    guard ``start`` registered for that host and port in front of viser's ``process_request``.
    Other servers (another host or port, others' code) get websockets' own ``serve``, unchanged."""
    import websockets.asyncio.server as module

    if getattr(module.serve, "sigmascope_guards", False):
        return
    original = module.serve

    class GuardedServe(original):
        sigmascope_guards = True

        def __init__(self, handler, host=None, port=None, **kwargs):
            guard = _GUARDS.get((host, port))
            if guard is not None:
                kwargs["process_request"] = guard.wrap(kwargs.get("process_request"))
            super().__init__(handler, host, port, **kwargs)

    GuardedServe.__name__ = GuardedServe.__qualname__ = original.__name__
    GuardedServe.__doc__ = original.__doc__
    module.serve = GuardedServe


@dataclass
class Viewer:
    """A running server and its views; ``url`` is where a browser finds it."""

    server: object
    host: str
    views: dict[str, LandscapeView | MujocoView] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)  # landscapes of runs it cannot draw

    @property
    def port(self) -> int:
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host or "0.0.0.0"
        return f"http://{host}:{self.port}"

    def show(self, name: str) -> None:
        """Show the landscape ``name``'s view and hide the others."""
        if name not in self.views:
            raise ViewerError(f"no view of {name!r}; views: {', '.join(self.views)}")
        for view_name, view in self.views.items():
            view.set_visible(view_name == name)
        position, look_at = self.views[name].camera()
        self.server.initial_camera.position, self.server.initial_camera.look_at = position, look_at
        for client in self.server.get_clients().values():  # and those already watching
            client.camera.position, client.camera.look_at = position, look_at

    def close(self) -> None:
        for view in self.views.values():
            view.close()
        self.server.stop()


def view_runs(runs: Sequence[tuple[str, RunRecord]], host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
              copies: int = 4) -> Viewer:
    """Start a server showing ``(source, record)`` runs: one view per landscape (2-D landscapes:
    ``LandscapeView``; MuJoCo tasks: ``MujocoView`` with ``copies`` perturbed copies), the first
    shown, a dropdown to switch when there are several."""
    groups: dict[str, list[tuple[str, RunRecord]]] = {}
    landscapes = {}
    skipped = set()
    for source, record in runs:
        try:
            landscape = for_record(record)
        except (LandscapeError, UnknownNameError) as error:  # of many records: say which one
            raise ViewerError(f"{source}: {error}") from None
        drawable = (landscape.dimension == 2 and landscape.box is not None) or landscape.replayable
        if not drawable:
            skipped.add(landscape.name)
            continue
        groups.setdefault(landscape.name, []).append((source, record))
        landscapes.setdefault(landscape.name, landscape)
    if not groups:
        raise ViewerError(f"none of these runs can be shown ({', '.join(sorted(skipped))}): the viewer shows "
                          "runs on 2-D landscapes and on MuJoCo tasks")
    server = start(host, port)
    viewer = Viewer(server, host, skipped=sorted(skipped))
    try:
        for name, group in groups.items():
            landscape = landscapes[name]
            if landscape.dimension == 2 and landscape.box is not None:
                viewer.views[name] = LandscapeView(server, landscape, group)
            else:
                viewer.views[name] = MujocoView(server, landscape, group, copies=copies)
        names = list(viewer.views)
        if len(names) > 1:
            chooser = server.gui.add_dropdown("landscape", tuple(names), initial_value=names[0])
            chooser.on_update(lambda _event: viewer.show(chooser.value))
        viewer.show(names[0])
    except BaseException:
        viewer.close()
        raise
    return viewer
