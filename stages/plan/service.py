"""The planner service: one process owns JAX (a GPU, or the CPU's XLA) and plans the requests of many
simulation workers in batches (:meth:`stages.plan.planner.Planner.plan_batch`).

``gmmloco eval`` starts one in its own process (a thread beside the eval's bookkeeping) when the planner
service is on; its workers (local processes or Ray tasks) simulate on the CPU and send their plans there::

    with PlannerService(batch_size=16) as svc:       # listens on 127.0.0.1, a free port, a random key
        address = svc.address                        # "host:port:key" -- hand it to the workers
    # in a worker (another process, a Ray task):
    use_service(address)                             # this process now plans on the service
    planner = stages.execute.planning.cached_planner(model, spec)   # a RemotePlanner
    planner.compile(start, task, key)                # compiled there (once for all workers)
    result, seconds = planner.plan(start, task, key, iterations=5)  # numpy PlanResult, from the service

Requests and answers are numpy only (StartState, Task, the PRNG key, WarmStart, the iteration count;
a numpy PlanResult back), pickled over a ``multiprocessing.connection`` socket authenticated with the
address's key. The service names a model by its artifact path (``model.path``; it loads each path once
and checks the model id against the worker's) or by a name given to it in ``models=``.

Batching: the service's planning thread waits for a request, then up to ``window_s`` (default 10 ms)
for more, or until ``batch_size`` have come, takes everything that is queued, and plans it grouped by
planner (model and :class:`PlannerSpec` apart from the iteration count, so open-loop plans, MPC first
plans, replans and fallbacks of the same settings share a group per spec) and by cold / warm start. A
group is one :meth:`Planner.plan_batch` call padded to ``batch_size`` (one compilation per planner,
batch size and cold / warm, whatever the scenes and iteration counts); requests that arrive while a
batch runs make up the next one. A batched plan equals the lone plan of the same request to float
tolerance (tests/test_plan_batch.py), so results do not depend on which requests a plan was batched with.

``batched=False`` (the default on the CPU backend) plans every request alone (:meth:`Planner.plan`, one
compilation per planner, in the order they came): on the 2-core CPU a batch of two MPC replans took
1.7-2.5 x one (at most a fifth more plans per second), the workers' requests seldom came together, and a
lone request padded to a batch would pay the batch's cost (docs/eval.md); the service then shares one
compiled planner among the workers.

Each worker has one outstanding request at a time (an MPC run waits for its replan; the realtime driver
plans one at a time), so ``batch_size`` = the number of workers is the most a batch holds. The
``seconds`` a :class:`RemotePlanner` returns is the wall time the worker waited (queue, batch mates,
transfer): the replan latency an MPC run sees.

Ray: ``gmmloco eval --ray-address`` passes the address to its tasks as an argument. The service listens
on ``GMMLOCO_PLANNER_SERVICE_HOST`` (default 127.0.0.1: the tasks of a single-machine Ray instance);
on a multi-node cluster set it to an address of this machine the nodes reach, or to 0.0.0.0 (every
interface; the tasks are given this machine's host name), the driver node being the GPU node. Only
clients with the address's key can connect.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import queue
import secrets
import socket
import threading
import time
from collections.abc import Mapping
from multiprocessing import AuthenticationError
from multiprocessing.connection import Client, Listener
from typing import Any

import jax
import numpy as np

from stages import errors
from stages.plan.planner import (
    Planner,
    PlannerSpec,
    PlanResult,
    WarmStart,
    iteration_capacity,
    shared_planner,
)
from stages.vae.api import StartState

#: seconds the service waits after a request for more to batch with it
DEFAULT_WINDOW_S = 0.01
HOST_ENV = "GMMLOCO_PLANNER_SERVICE_HOST"
#: seconds a worker waits for the service to answer its first message (plans may take minutes: no limit)
HELLO_TIMEOUT_S = 60.0
#: error types an answer may carry back to the worker as themselves (others arrive as RuntimeError)
_ERRORS = {c.__name__: c for c in (errors.UsageError, errors.ArtifactError, errors.GmmlocoError, ValueError)}


def device_name() -> str:
    """This process's JAX device, e.g. ``cpu`` or ``NVIDIA H100 80GB HBM3``."""
    d = jax.devices()[0]
    return "cpu" if d.platform == "cpu" else str(getattr(d, "device_kind", d.platform))


def model_ref(model: Any) -> str:
    """How a worker names its model to the service: the artifact path, else the model id."""
    return str(getattr(model, "path", "") or getattr(model, "model_id", ""))


def _numpy(tree: Any) -> Any:
    return None if tree is None else jax.tree.map(np.asarray, tree)


@dataclasses.dataclass
class _Request:
    conn: Any
    lock: threading.Lock
    kind: str  # compile | plan
    rid: int
    ref: str
    model_id: str
    spec: PlannerSpec
    start: Any
    task: Any
    key: Any
    warm: Any
    iterations: int | None = None

    @property
    def group(self) -> tuple:
        """Requests of one group are planned in one batch: the same planner, cold / warm and task shapes."""
        shapes = tuple(np.shape(a) for a in jax.tree.leaves(self.task))
        spec = dataclasses.replace(self.spec, iterations=iteration_capacity(self.spec.iterations))
        return self.kind, self.ref, self.model_id, spec, self.warm is not None, shapes


class PlannerService:
    """A planner service in a thread of this process (see the module docstring). ``start()`` / ``close()``,
    or use it as a context manager. ``stats()``: requests, batches and seconds so far."""

    def __init__(self, batch_size: int, *, window_s: float = DEFAULT_WINDOW_S, host: str | None = None,
                 port: int = 0, models: Mapping[str, Any] | None = None, batched: bool | None = None):
        if int(batch_size) < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.batch_size = int(batch_size)
        self.window_s = float(window_s)
        self._authkey = secrets.token_bytes(16)
        host = host or os.environ.get(HOST_ENV) or "127.0.0.1"
        self._listener = Listener((host, int(port)), authkey=self._authkey)
        # listening on every interface: the workers are told this machine's name
        name = socket.gethostname() if host in ("0.0.0.0", "::") else host
        self._address = f"{name}:{self._listener.address[1]}:{self._authkey.hex()}"
        self._models: dict[str, Any] = dict(models or {})
        self._batched = batched
        self._queue: queue.Queue[_Request] = queue.Queue()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._conns: list[Any] = []
        self.info: dict[str, str] = {}
        self._stats = {"requests": 0, "batches": 0, "largest_batch": 0, "compile_seconds": 0.0, "plan_seconds": 0.0}

    @property
    def address(self) -> str:
        """``host:port:key``: where the workers connect, and the key they need."""
        return self._address

    def start(self) -> PlannerService:
        self.info = {"backend": jax.default_backend(), "device": device_name()}  # JAX starts here, in this thread
        if self._batched is None:
            self._batched = self.info["backend"] != "cpu"
        for target, name in ((self._accept, "accept"), (self._serve, "plan")):
            t = threading.Thread(target=target, name=f"gmmloco-planner-service-{name}", daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def close(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        if self._threads and self._threads[0].is_alive():  # wake the accept() it blocks in (closing the socket does not)
            host, port = self._listener.address
            with contextlib.suppress(OSError, EOFError, AuthenticationError):
                Client(("127.0.0.1" if host in ("0.0.0.0", "::") else host, port), authkey=self._authkey).close()
        with contextlib.suppress(OSError):
            self._listener.close()
        for conn in list(self._conns):
            with contextlib.suppress(OSError):
                conn.close()
        for t in self._threads:
            t.join(timeout=5.0)

    def __enter__(self) -> PlannerService:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def stats(self) -> dict[str, Any]:
        s = dict(self._stats)
        s["mean_batch"] = s["requests"] / s["batches"] if s["batches"] else 0.0
        return {**s, "batch_size": self.batch_size if self._batched else 1, "window_s": self.window_s, **self.info}

    # -- connections ------------------------------------------------------------------------------

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                conn = self._listener.accept()
            except (OSError, EOFError, AuthenticationError):  # closed, or a client without the key
                if self._stop.is_set():
                    return
                continue
            if self._stop.is_set():  # close()'s wake-up call
                conn.close()
                return
            self._conns.append(conn)
            threading.Thread(target=self._read, args=(conn, threading.Lock()), daemon=True,
                             name="gmmloco-planner-service-conn").start()

    def _read(self, conn: Any, lock: threading.Lock) -> None:
        while not self._stop.is_set():
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                return
            if msg[0] == "hello":
                _send(conn, lock, ("hello", self.info))
            else:
                self._queue.put(_Request(conn, lock, *msg))

    # -- planning ---------------------------------------------------------------------------------

    def _gather(self) -> list[_Request]:
        """The next batch: a request, those that come within the window (or until the batch is full),
        and whatever else is queued by then."""
        try:
            items = [self._queue.get(timeout=0.2)]
        except queue.Empty:
            return []
        deadline = time.perf_counter() + self.window_s
        while len(items) < self.batch_size:
            left = deadline - time.perf_counter()
            if left <= 0:
                break
            try:
                items.append(self._queue.get(timeout=left))
            except queue.Empty:
                break
        while True:
            try:
                items.append(self._queue.get_nowait())
            except queue.Empty:
                return items

    def _serve(self) -> None:
        """The planning thread: batches until close() (a failing batch fails its requests, not the thread)."""
        while not self._stop.is_set():
            items = self._gather()
            groups: dict[tuple, list[_Request]] = {}
            for r in items:
                groups.setdefault(r.group, []).append(r)
            for (kind, *_), group in sorted(groups.items(), key=lambda kv: kv[0][0] != "compile"):
                try:
                    answers = self._compile(group) if kind == "compile" else self._plan(group)
                except Exception as exc:  # the requests fail, the service goes on
                    for r in group:
                        _send(r.conn, r.lock, ("error", r.rid, type(exc).__name__, str(exc).splitlines()[0] if str(exc) else ""))
                    continue
                for r, a in zip(group, answers, strict=True):
                    _send(r.conn, r.lock, ("done", r.rid, a))

    def _planner(self, r: _Request) -> Planner:
        model = self._models.get(r.ref) or _load_model(r.ref, r.model_id)
        have = getattr(model, "model_id", "")
        if r.model_id and have and have != r.model_id:
            raise errors.ArtifactError(f"the planner service's {r.ref} is model {have}, the worker's is {r.model_id}: "
                                       "the file changed during the eval; run it again")
        return shared_planner(model, r.spec)

    def _compile(self, group: list[_Request]) -> list[float]:
        """Compile the planner for these shapes (batched: for batches of ``batch_size``): the first request
        of a group compiles, the others find it done (0 s)."""
        out = []
        for r in group:
            planner = self._planner(r)
            secs = (planner.compile_batch(r.start, r.task, r.key, self.batch_size, warm=r.warm) if self._batched
                    else planner.compile(r.start, r.task, r.key, warm=r.warm))
            self._stats["compile_seconds"] += secs
            out.append(secs)
        return out

    def _plan(self, group: list[_Request]) -> list[tuple[PlanResult, dict]]:
        planner = self._planner(group[0])
        if self._batched:
            calls = [group]
        else:  # one at a time
            calls = [[r] for r in group]
        out = []
        for call in calls:
            if self._batched:
                results, secs = planner.plan_batch([r.start for r in call], [r.task for r in call], [r.key for r in call],
                                                   [r.iterations for r in call], [r.warm for r in call],
                                                   batch_size=self.batch_size)
            else:
                r = call[0]
                res, secs = planner.plan(r.start, r.task, r.key, warm=r.warm, iterations=r.iterations)
                results = [res]
            s = self._stats
            s["requests"] += len(call)
            s["batches"] += -(-len(call) // (self.batch_size if self._batched else 1))
            s["largest_batch"] = max(s["largest_batch"], min(len(call), self.batch_size))
            s["plan_seconds"] += secs
            info = {"batch": len(call), "batch_seconds": float(secs)}
            out += [(res, info) for res in results]
        return out


#: models the services of this process loaded, by path: a later service (the next eval of a session, a
#: test) plans on the planners compiled for them (shared_planner keys its planners by model)
_MODELS: dict[str, Any] = {}


def _load_model(path: str, model_id: str) -> Any:
    model = _MODELS.get(path)
    if model is None or (model_id and getattr(model, "model_id", "") != model_id):  # new, or the file changed
        from stages.vae import load_latent_model

        model = _MODELS[path] = load_latent_model(path)
    return model


def _send(conn: Any, lock: threading.Lock, msg: tuple) -> None:
    with lock, contextlib.suppress(OSError, EOFError):  # a worker that went away gets no answer
        conn.send(msg)


# ----------------------------------------------------------------------------------------------
# the worker's side
# ----------------------------------------------------------------------------------------------


def parse_address(address: str) -> tuple[str, int, bytes]:
    host, port, key = str(address).rsplit(":", 2)
    return host, int(port), bytes.fromhex(key)


class ServiceClient:
    """One connection to a planner service (thread-safe: one request at a time)."""

    def __init__(self, address: str):
        host, port, key = parse_address(address)
        self.address, self.where = address, f"{host}:{port}"
        try:
            self._conn = Client((host, port), authkey=key)
        except (OSError, AuthenticationError) as exc:
            raise RuntimeError(f"cannot reach the planner service at {self.where} ({exc or type(exc).__name__})") from None
        self._lock = threading.Lock()
        self._next = 0
        self._planners: dict[tuple, RemotePlanner] = {}
        self._conn.send(("hello",))
        if not self._conn.poll(HELLO_TIMEOUT_S):
            raise RuntimeError(f"the planner service at {self.where} did not answer within {HELLO_TIMEOUT_S:g} s")
        self.info: dict[str, str] = self._conn.recv()[1]

    def call(self, kind: str, *payload: Any) -> Any:
        with self._lock:
            rid, self._next = self._next, self._next + 1
            try:
                self._conn.send((kind, rid, *payload))
                msg = self._conn.recv()
            except (EOFError, OSError):
                raise RuntimeError(f"the planner service at {self.where} closed the connection") from None
        if msg[0] == "error":
            raise _ERRORS.get(msg[2], RuntimeError)(f"planner service: {msg[3]}" if msg[2] not in _ERRORS else msg[3])
        return msg[2]

    def planner(self, model: Any, spec: PlannerSpec) -> RemotePlanner:
        key = (id(model), dataclasses.replace(spec, iterations=iteration_capacity(spec.iterations)))
        if key not in self._planners:
            self._planners[key] = RemotePlanner(model, spec, self)
        return self._planners[key]

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._conn.close()


class RemotePlanner(Planner):
    """A :class:`Planner` whose ``compile`` and ``plan`` run on a planner service; decoding and reward
    terms (``decode_jit``, ``terms``) run here. ``plan`` returns (numpy result, seconds waited)."""

    def __init__(self, model: Any, spec: PlannerSpec, client: ServiceClient):
        super().__init__(model, spec)
        self.client = client
        self._ref, self._model_id = model_ref(model), str(getattr(model, "model_id", ""))
        self.last_batch: dict | None = None  # the batch the last plan was in: {"batch": n, "batch_seconds": s}

    def compile(self, start: Any, task: Any, key: Any, warm: WarmStart | None = None, iterations: int | None = None) -> float:
        self._iterations(iterations)
        return float(self.client.call("compile", self._ref, self._model_id, self.spec, _numpy(StartState(*start)),
                                      _numpy(task), np.asarray(key, np.uint32), _numpy(warm)))

    def plan(self, start: Any, task: Any, key: Any, warm: WarmStart | None = None,
             iterations: int | None = None) -> tuple[PlanResult, float]:
        n = self._iterations(iterations)
        t0 = time.perf_counter()
        res, self.last_batch = self.client.call("plan", self._ref, self._model_id, self.spec, _numpy(StartState(*start)),
                                                _numpy(task), np.asarray(key, np.uint32),
                                                None if warm is None else _numpy(WarmStart(*warm)), n)
        return res, time.perf_counter() - t0

    def __call__(self, start: Any, task: Any, key: Any, warm: WarmStart | None = None,
                 iterations: int | None = None) -> tuple[PlanResult, float]:
        res, secs = self.plan(start, task, key, warm, iterations)
        return jax.device_put(res), secs

    def plan_batch(self, *args: Any, **kwargs: Any) -> Any:
        raise TypeError("a RemotePlanner sends one request at a time (the service batches the requests of all "
                        "workers); call plan_batch on the service's Planner")


_CLIENT: ServiceClient | None = None


def use_service(address: str | None) -> ServiceClient | None:
    """Plan on the service at ``address`` from now on in this process (None: plan here again). The plan
    stage's ``auto`` choices that depend on the backend (the GMMVI eta search) follow the service's."""
    global _CLIENT
    from stages.plan import stage

    if _CLIENT is not None and (address is None or _CLIENT.address != address):
        _CLIENT.close()
        _CLIENT = None
    if address is not None and _CLIENT is None:
        _CLIENT = ServiceClient(address)
    stage.PLANNER_BACKEND = _CLIENT.info["backend"] if _CLIENT is not None else None
    return _CLIENT


def current_client() -> ServiceClient | None:
    """The service this process plans on (:func:`use_service`), or None."""
    return _CLIENT
