"""Data-parallel gradients on the CPU: each batch split over local processes, one torch thread each.

The model's matrices are small (64 wide, a few hundred rows per sample), and torch's intra-op
threads share them out poorly: on 2 cores, 2 threads give ~1.2x the training samples/s of one,
while two processes side by side give 2.0x (``python -m benchmarks.learner``). So training can run
as ``processes`` ranks of a gloo process group on loopback: rank 0 is the caller, the others are
helpers started as ``python -m takead.policy.parallel``. Every step:

1. rank 0 broadcasts a header (which parameters train, the batch size, the forward's switches)
   and the current weights, and sends each helper its shard of the batch's observations;
2. every rank runs the forward pass on its shard; the helpers send their outputs to rank 0;
3. rank 0 computes the loss and its metrics on the whole batch's outputs, with the caller's loss
   function as one process would, and sends each helper the loss's gradient with respect to that
   helper's outputs;
4. every rank back-propagates its shard; the parameter gradients are summed onto rank 0.

So the loss, the metrics and the gradient are the whole batch's, up to float rounding (a shard's
matrix products may round apart from the whole batch's; the gradient is a sum), which a test checks
against one process; bit-reproducible for a fixed number of processes.
The helpers hold no data and no optimiser: only the model, whose weights come with every step.
Nothing is pickled: tensors go over gloo, the model's config as JSON on the helper's command line.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
from collections.abc import Callable
from datetime import timedelta

import numpy as np
import torch
import torch.distributed as dist
from torch import Tensor

from takead.config import ModelConfig, from_dict
from takead.policy.model import DrivingModel, ModelOutput

HOST = "127.0.0.1"  # every rank on this machine, every byte over loopback
TIMEOUT = timedelta(hours=6)  # a helper waits for the next step while the round collects
_STOP, _STEP = 0, 1

LossFn = Callable[[ModelOutput], tuple[Tensor, dict]]


class Group:
    """A gloo process group of this machine's ranks over loopback, owned by whoever made it (not
    torch.distributed's one default group: a process may train with several in turn)."""

    def __init__(self, store: dist.Store, rank: int, size: int):
        opts = dist.ProcessGroupGloo._Options()
        opts._devices = [dist.ProcessGroupGloo.create_device(hostname=HOST)]
        opts._timeout = TIMEOUT
        self.pg = dist.ProcessGroupGloo(store, rank, size, opts)

    def broadcast(self, t: Tensor) -> None:
        self.pg.broadcast(t, 0).wait()

    def send(self, t: Tensor, dst: int) -> None:
        self.pg.send([t], dst, 0).wait()

    def recv(self, t: Tensor, src: int) -> None:
        self.pg.recv([t], src, 0).wait()

    def reduce(self, t: Tensor) -> None:
        """The sum of every rank's ``t`` into rank 0's."""
        self.pg.reduce(t, 0, dist.ReduceOp.SUM).wait()


def output_fields(out: ModelOutput) -> list[Tensor]:
    """The model's outputs as a list, in a fixed order (the perception heads' when present)."""
    heads = [] if out.det is None else [out.det, out.pred, out.pred_logits]
    return [out.traj_logits, *out.ctrl_logits, *heads]


def as_output(fields: list[Tensor]) -> ModelOutput:
    heads = fields[4:] if len(fields) > 4 else [None, None, None]
    return ModelOutput(fields[0], tuple(fields[1:4]), *heads)


def _flat(tensors: list[Tensor], n: int) -> Tensor:
    return torch.cat([t.reshape(n, -1) for t in tensors], dim=1)


def _unflat(flat: Tensor, shapes: list[tuple[int, ...]]) -> list[Tensor]:
    sizes = [int(np.prod(s)) for s in shapes]
    return [c.reshape(len(flat), *s) for c, s in zip(flat.split(sizes, dim=1), shapes)]


class LocalGradients:
    """One process: the forward pass, the loss, ``backward`` (the reference every mode must match)."""

    processes = 1

    def __init__(self, model: DrivingModel):
        self.model = model

    def backward(self, obs: dict[str, Tensor], loss_fn: LossFn, heads: bool, split_queries: bool) -> tuple[Tensor, dict]:
        """``loss_fn(model(obs))``; leaves ``p.grad`` = the loss's gradient (when it has one)."""
        loss, metrics = loss_fn(self.model(obs, heads=heads, split_queries=split_queries))
        if loss.requires_grad:
            loss.backward()
        return loss, metrics

    def close(self) -> None:
        pass


class ParallelGradients:
    """:class:`LocalGradients`' contract over ``processes`` local processes (this one is rank 0)."""

    def __init__(self, model: DrivingModel, processes: int):
        if processes < 2:
            raise ValueError(f"ParallelGradients needs at least 2 processes, got {processes}")
        if next(model.parameters()).device.type != "cpu":
            raise ValueError("data-parallel processes are for the CPU; a GPU learner runs in one process")
        self.model, self.processes = model, processes
        self.params = list(model.parameters())
        self.obs_shapes = model.cfg.observation_shapes()
        store = dist.TCPStore(HOST, 0, processes, True, timeout=TIMEOUT, wait_for_workers=False)
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        spec = json.dumps(dataclasses.asdict(model.cfg))
        self.helpers = [subprocess.Popen([sys.executable, "-m", "takead.policy.parallel", "--rank", str(r), "--world",
                                          str(processes), "--port", str(store.port), "--model", spec], env=env)
                        for r in range(1, processes)]
        try:
            self.group = Group(store, 0, processes)
            for b in model.buffers():  # the vocabulary: once
                self.group.broadcast(b.detach().contiguous())
        except Exception:
            self._kill()
            raise
        self.closed = False

    def backward(self, obs: dict[str, Tensor], loss_fn: LossFn, heads: bool, split_queries: bool) -> tuple[Tensor, dict]:
        """:meth:`LocalGradients.backward`'s result, over every process; a helper gone is an error
        naming it (and then every helper stops: the group cannot go on without one)."""
        if self.closed:
            raise RuntimeError("these data-parallel processes were closed")
        try:
            return self._step(obs, loss_fn, heads, split_queries)
        except RuntimeError as exc:  # gloo: a peer closed its connection or timed out
            gone = [f"rank {r} (pid {h.pid}) exited with code {h.poll()}" for r, h in enumerate(self.helpers, 1)
                    if h.poll() is not None]
            self.closed = True
            self._kill()
            raise RuntimeError("data-parallel training lost a helper: " + ("; ".join(gone) or str(exc))) from exc

    def _step(self, obs: dict[str, Tensor], loss_fn: LossFn, heads: bool, split_queries: bool) -> tuple[Tensor, dict]:
        n = len(obs["command"])
        sizes = [len(s) for s in np.array_split(np.arange(n), self.processes)]
        train = [p.requires_grad for p in self.params]
        self.group.broadcast(torch.tensor([_STEP, n, int(heads), int(split_queries), *train], dtype=torch.int64))
        self.group.broadcast(torch.cat([p.detach().reshape(-1) for p in self.params]))
        flat_obs = self._flat_obs(obs, n)
        starts = np.cumsum([0, *sizes])
        for r in range(1, self.processes):
            if sizes[r]:
                self.group.send(flat_obs[starts[r]:starts[r + 1]].contiguous(), r)
        own = output_fields(self.model({k: v[:sizes[0]] for k, v in obs.items()}, heads=heads,
                                       split_queries=split_queries))
        shapes = [tuple(f.shape[1:]) for f in own]
        width = sum(int(np.prod(s)) for s in shapes)
        parts = [_flat([f.detach() for f in own], sizes[0])]
        for r in range(1, self.processes):
            if sizes[r]:
                buf = torch.empty(sizes[r], width)
                self.group.recv(buf, r)
                parts.append(buf)
        leaves = [f.requires_grad_() for f in _unflat(torch.cat(parts), shapes)]
        loss, metrics = loss_fn(as_output(leaves))
        grads = torch.autograd.grad(loss, leaves, allow_unused=True) if loss.requires_grad else [None] * len(leaves)
        # the outputs the loss does not use take no part in the backward pass (their heads keep no gradient)
        fields = torch.tensor([g is not None for g in grads], dtype=torch.int64)
        grads = [torch.zeros_like(x) if g is None else g for g, x in zip(grads, leaves)]
        flat_grads = _flat(grads, n)
        for r in range(1, self.processes):
            if sizes[r]:
                self.group.send(fields, r)
                self.group.send(flat_grads[starts[r]:starts[r + 1]].contiguous(), r)
        total, used = _backward_shard(own, [g[:sizes[0]] for g in grads], fields, self.params, train)
        self.group.reduce(total)
        if loss.requires_grad:  # the parameters the outputs do not depend on keep no gradient, as with one process
            _set_grads(total, [p for p, t in zip(self.params, train) if t], used)
        return loss, metrics

    def _flat_obs(self, obs: dict[str, Tensor], n: int) -> Tensor:
        for k in self.obs_shapes:
            if obs[k].dtype != torch.float32:
                raise TypeError(f"observation {k!r} is {obs[k].dtype}; parallel training sends float32")
        return _flat([obs[k] for k in self.obs_shapes], n)

    def close(self) -> None:
        """Stop the helpers (they exit on the stop header) and leave the process group."""
        if getattr(self, "closed", True):
            return
        self.closed = True
        try:
            self.group.broadcast(torch.tensor([_STOP, 0, 0, 0, *([0] * len(self.params))], dtype=torch.int64))
        finally:
            for h in self.helpers:
                try:
                    h.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    h.kill()

    def _kill(self) -> None:
        for h in self.helpers:
            h.kill()
            h.wait()

    def __del__(self):
        if not getattr(self, "closed", True):
            self._kill()


def _backward_shard(outputs: list[Tensor], grads: list[Tensor], fields: Tensor, params: list[Tensor],
                    train: list[bool]) -> tuple[Tensor, list[bool]]:
    """This shard's gradient of every training parameter through the outputs ``fields`` marks,
    flattened (zeros where it has none), and which of the parameters those outputs depend on."""
    wanted = [p for p, t in zip(params, train) if t]
    pick = [i for i, f in enumerate(fields.tolist()) if f]
    got = [None] * len(wanted)
    if pick:
        got = torch.autograd.grad([outputs[i] for i in pick], wanted, [grads[i] for i in pick], allow_unused=True)
    flat = torch.cat([(torch.zeros_like(p) if g is None else g).reshape(-1) for p, g in zip(wanted, got)])
    return flat, [g is not None for g in got]


def _set_grads(total: Tensor, params: list[Tensor], used: list[bool]) -> None:
    for p, g, u in zip(params, total.split([p.numel() for p in params]), used):
        p.grad = g.view_as(p) if u else None


def layout(processes: int, threads: int, device: torch.device) -> tuple[int, int]:
    """``(processes, torch threads each)`` of training asked for ``processes`` (0 = one per thread)
    with ``threads`` torch threads in all, on ``device`` (a GPU: one process)."""
    n = 1 if device.type != "cpu" else threads if processes == 0 else processes
    return (n, 1) if n > 1 else (1, threads)


def gradients(model: DrivingModel, processes: int) -> LocalGradients | ParallelGradients:
    """The training step's gradient computation over ``processes`` processes (1: this one)."""
    return LocalGradients(model) if processes <= 1 else ParallelGradients(model, processes)


# -- a helper rank ---------------------------------------------------------------------------------
def serve(rank: int, world: int, port: int, model_cfg: ModelConfig) -> None:
    """Run steps for rank 0 until it sends the stop header (or goes away: gloo then raises)."""
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    group = Group(dist.TCPStore(HOST, port, world, False, timeout=TIMEOUT), rank, world)
    vocab = torch.zeros(model_cfg.vocab_size, model_cfg.plan_points, 2)
    model = DrivingModel(model_cfg, vocab).train()
    for b in model.buffers():
        group.broadcast(b)
    params = list(model.parameters())
    flat = torch.zeros(sum(p.numel() for p in params))
    for p, chunk in zip(params, flat.split([p.numel() for p in params])):
        p.data = chunk.view_as(p)  # the weights broadcast every step land in the model directly
    obs_shapes = model_cfg.observation_shapes()
    obs_width = sum(int(np.prod(s)) for s in obs_shapes.values())
    header = torch.zeros(4 + len(params), dtype=torch.int64)
    while True:
        group.broadcast(header)
        cmd, n, heads, split = (int(x) for x in header[:4])
        if cmd == _STOP:
            return
        train = [bool(x) for x in header[4:]]
        for p, t in zip(params, train):
            p.requires_grad_(t)
        group.broadcast(flat)
        size = len(np.array_split(np.arange(n), world)[rank])
        if not size:
            group.reduce(torch.zeros(sum(p.numel() for p, t in zip(params, train) if t)))
            continue
        x = torch.empty(size, obs_width)
        group.recv(x, 0)
        obs = dict(zip(obs_shapes, _unflat(x, list(obs_shapes.values()))))
        outs = output_fields(model(obs, heads=bool(heads), split_queries=bool(split)))
        shapes = [tuple(f.shape[1:]) for f in outs]
        group.send(_flat([f.detach() for f in outs], size), 0)
        fields = torch.zeros(len(outs), dtype=torch.int64)
        group.recv(fields, 0)
        g = torch.empty(size, sum(int(np.prod(s)) for s in shapes))
        group.recv(g, 0)
        group.reduce(_backward_shard(outs, _unflat(g, shapes), fields, params, train)[0])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="A helper rank of data-parallel training (started by rank 0).")
    p.add_argument("--rank", type=int, required=True)
    p.add_argument("--world", type=int, required=True)
    p.add_argument("--port", type=int, required=True)
    p.add_argument("--model", required=True, help="the ModelConfig as JSON")
    args = p.parse_args(argv)
    try:
        serve(args.rank, args.world, args.port, from_dict(ModelConfig, json.loads(args.model), "--model"))
    except RuntimeError as exc:  # gloo: rank 0 went away (killed, crashed) or stopped answering
        print(f"takead.policy.parallel rank {args.rank}: stopping, rank 0 is gone ({str(exc).splitlines()[0]})",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
