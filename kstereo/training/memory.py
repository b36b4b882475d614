"""Will a training step fit in memory? A measured estimate, made before the first step.

[`kstereo.training.Trainer.fit`][kstereo.training.engine.Trainer.fit] calls
[`check_step_memory`][kstereo.training.memory.check_step_memory] before anything is written to the run folder, and
refuses a configuration whose step cannot fit
([`InsufficientMemoryError`][kstereo.training.memory.InsufficientMemoryError], naming what to lower) instead of letting
the kernel kill the process minutes later.

Method:

1. **Probe.** One forward and backward pass of the model at batch 1, on an input of the first
   batch's size (the crop), with the run's iterations and precision, in training mode. The probe
   leaves no trace: the model's buffers (batch-norm statistics) and every RNG are restored, the
   gradients dropped, the optimizer untouched; a resumed run stays bit-exact.
2. **Measure** the peak memory of the probe:

   - CPU: the bytes of the live tensor storages, counted by a ``TorchDispatchMode``: a storage
     counts from the operator that returns it until it is freed (a weak-reference callback), the
     parameters, buffers and inputs never. Independent of the allocator: the process's resident
     size is not a usable measure, since ``malloc`` keeps freed memory (the RSS peak of a second,
     identical step of ``wavelet_raft`` at 192x384 was 3.3 GiB against 6.1 GiB for the first) and
     the first touches of the library's code and caches inflate the first pass.
   - CUDA (and accelerators with the same API): ``max_memory_allocated`` after
     ``reset_peak_memory_stats``.

3. **Scale.** ``need = 1.25 * (batch * (probe - gradients) + gradients + optimizer) + 64 MiB``, where
   ``batch`` is this process's share of the global batch, ``gradients`` the size of the trainable
   parameters (allocated once, whatever the batch) and ``optimizer`` what AdamW adds at its first
   step: its two moments and a temporary copy for the update (three times the parameters; one time
   when the moments were restored from a checkpoint). The activations grow linearly with the batch;
   the margin (`MARGIN`, 1.25, and `MARGIN_BYTES`) covers the loss, the batch itself,
   library workspaces and the allocator's slack. Measured on the 2-core CPU machine against the
   real first step at batch 4 (docs/api/training.md, "The memory check"): ``wavelet_raft_small``
   at 192x384, 12 iterations, estimated 2101 MiB before the margin and 2690 MiB with it, for a
   real tensor peak of 2143 MiB (RSS +2011 MiB); ``wavelet_raft`` at the same size, 6.4 / 8.1 GiB
   for a real 6.5 GiB (RSS +5.6 GiB). The estimate before the margin is within 2 % of the real
   peak, a little under it: the margin is what makes it safe.
4. **Compare** with the memory available now: ``MemAvailable`` of ``/proc/meminfo`` or, when the
   process's cgroup (v1 or v2) is limited, its limit less its usage (page cache not counted), the
   smaller of the two; divided by the processes of this host (``LOCAL_WORLD_SIZE``) in a
   multi-process CPU run. On an accelerator: its free memory plus what PyTorch holds cached.

The check costs one extra forward/backward pass at batch 1 (a fraction of a second for the tests'
tiny models). For a run of 4 iterations or more, a first probe with 1 iteration (memory only grows
with the iterations) refuses early, with a lower bound, a configuration that cannot fit anyway:
``--recipe paper`` on a 24 GiB CPU machine is refused after that cheap probe instead of the full
one. The check cannot help a configuration that does not fit even at batch 1: that probe itself
runs out of memory. Skip it with ``Trainer(memory_check=False)`` / ``kstereo train --no-memory-check``.
"""

from __future__ import annotations

import functools
import math
import weakref
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_flatten

__all__ = [
    "MARGIN",
    "MARGIN_BYTES",
    "InsufficientMemoryError",
    "MemoryEstimate",
    "available_memory",
    "check_step_memory",
    "estimate_step_memory",
    "format_bytes",
]

#: Relative safety margin on the scaled estimate.
MARGIN = 1.25
#: Absolute safety margin (bytes) added to the scaled estimate.
MARGIN_BYTES = 64 * 2**20
_NO_LIMIT = 2**60  # cgroup v1 writes "no limit" as a huge number


class InsufficientMemoryError(ValueError):
    """Raised before the first step when the step's estimated memory exceeds what is available."""


def format_bytes(n: float) -> str:
    """``1536 * 2**20`` → ``'1.5 GiB'``.

    Examples:
        >>> format_bytes(1536 * 2**20), format_bytes(3 * 2**20), format_bytes(512)
        ('1.5 GiB', '3.0 MiB', '512 B')
    """
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if abs(n) >= size:
            return f"{n / size:.1f} {unit}"
    return f"{int(n)} B"


@dataclass(frozen=True)
class MemoryEstimate:
    """The memory one training step is estimated to need (bytes), and how it was found.

    Attributes:
        probe: the measured peak increase of the batch-1 probe.
        per_sample: the part of it that grows with the batch (the probe less the gradients).
        fixed: what does not grow with the batch: gradients and AdamW's state and update.
        batch: the batch of this process.
        method: how the probe was measured.
        image_size: ``(H, W)`` of the probe's input.
        iters: update iterations of the probe.
    """

    probe: int
    per_sample: int
    fixed: int
    batch: int
    method: str
    image_size: tuple[int, int]
    iters: int

    @property
    def scaled(self) -> int:
        """``batch * per_sample + fixed``, without the margin."""
        return self.batch * self.per_sample + self.fixed

    @property
    def need(self) -> int:
        """The estimate with the margin: what must be available."""
        return math.ceil(MARGIN * self.scaled) + MARGIN_BYTES


# ---------------------------------------------------------------- what is available


def _read_int(path: Path) -> int | None:
    try:
        text = path.read_text().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def _cgroup_available() -> tuple[int, str] | None:
    root = Path("/sys/fs/cgroup")
    candidates = []
    # v2: the process's own group (usually "/" inside a container), then the mount's root
    try:
        for line in Path("/proc/self/cgroup").read_text().splitlines():
            if line.startswith("0::"):
                candidates.append((root / line[3:].lstrip("/"), "memory.max", "memory.current", "inactive_file"))
    except OSError:
        pass
    candidates.append((root, "memory.max", "memory.current", "inactive_file"))
    candidates.append((root / "memory", "memory.limit_in_bytes", "memory.usage_in_bytes", "total_inactive_file"))
    for folder, limit_name, usage_name, inactive_key in candidates:
        limit, usage = _read_int(folder / limit_name), _read_int(folder / usage_name)
        if limit is None or usage is None or limit >= _NO_LIMIT:
            continue
        inactive = 0
        try:
            for line in (folder / "memory.stat").read_text().splitlines():
                key, _, value = line.partition(" ")
                if key == inactive_key and value.strip().isdigit():
                    inactive = int(value)
        except OSError:
            pass
        return max(limit - max(usage - inactive, 0), 0), f"the cgroup limit {format_bytes(limit)}"
    return None


def _meminfo_available() -> int | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def available_memory(device: torch.device | str = "cpu") -> tuple[int, str] | None:
    """The memory available to this process now (bytes) and where the number comes from.

    CPU: ``MemAvailable`` or, when smaller, the cgroup's limit less its usage; an accelerator with
    PyTorch's CUDA-style API: its free memory plus PyTorch's cached, unused blocks. ``None`` where
    it cannot be told.

    Examples:
        >>> found = available_memory("cpu")
        >>> found is None or (found[0] >= 0 and isinstance(found[1], str))
        True
    """
    device = torch.device(device)
    if device.type != "cpu":
        module = _accelerator_module(device)
        if module is None or not hasattr(module, "mem_get_info"):
            return None
        free, total = module.mem_get_info(device)
        cached = module.memory_reserved(device) - module.memory_allocated(device)
        return int(free + cached), f"free on {device} of {format_bytes(total)}"
    found: list[tuple[int, str]] = []
    meminfo = _meminfo_available()
    if meminfo is not None:
        found.append((meminfo, "MemAvailable in /proc/meminfo"))
    cgroup = _cgroup_available()
    if cgroup is not None:
        found.append(cgroup)
    return min(found) if found else None


# ---------------------------------------------------------------- measuring the probe


def _accelerator_module(device: torch.device) -> Any:
    try:
        module = torch.get_device_module(device.type)
    except (RuntimeError, AttributeError):
        return None
    needed = ("reset_peak_memory_stats", "max_memory_allocated", "memory_allocated", "synchronize")
    return module if all(hasattr(module, name) for name in needed) else None


class _TensorMeter(TorchDispatchMode):
    """Counts the bytes of the tensor storages that the operators run inside it allocate, and their peak.

    A storage counts from the operator that first returns it until it is freed (a weak-reference
    callback: PyTorch keeps one Python object per live storage); storages known beforehand
    (`known`: the model's parameters and buffers, the inputs) never count, so that views and
    in-place results of them are not taken for allocations. Independent of the allocator: memory
    freed but kept by ``malloc`` or a caching allocator neither hides nor inflates anything.

    Examples:
        >>> with _TensorMeter() as meter:
        ...     x = torch.zeros(256, 1024)  # 1 MiB
        ...     y = x.view(-1)  # a view: no allocation
        ...     del x, y
        ...     z = torch.zeros(128, 1024)
        >>> meter.peak, meter.current
        (1048576, 524288)
    """

    def __init__(self) -> None:
        super().__init__()
        self.current = 0
        self.peak = 0
        self._live: dict[int, tuple[Any, int]] = {}

    def known(self, tensors: Any) -> None:
        """Mark the storages of ``tensors`` (an iterable) as existing already: they never count."""
        for t in tensors:
            if isinstance(t, Tensor) and t.layout == torch.strided:
                self._add(t.untyped_storage(), count=False)

    def _release(self, key: int, _ref: Any) -> None:
        entry = self._live.pop(key, None)
        if entry is not None:
            self.current -= entry[1]

    def _add(self, storage: Any, count: bool = True) -> None:
        key = int(storage._cdata)
        if key in self._live:
            return
        nbytes = int(storage.nbytes()) if count else 0
        self._live[key] = (weakref.ref(storage, functools.partial(self._release, key)), nbytes)
        self.current += nbytes
        if self.current > self.peak:
            self.peak = self.current

    def __torch_dispatch__(self, func: Any, types: Any, args: Any = (), kwargs: Any = None) -> Any:
        out = func(*args, **(kwargs or {}))
        outputs = (out,) if isinstance(out, Tensor) else out if isinstance(out, (tuple, list)) else ()
        for t in outputs:
            if isinstance(t, Tensor):
                if t.layout == torch.strided:
                    self._add(t.untyped_storage())
            elif isinstance(t, (tuple, list)):
                for u in tree_flatten(t)[0]:
                    if isinstance(u, Tensor) and u.layout == torch.strided:
                        self._add(u.untyped_storage())
        return out


class _PeakMeter:
    """The peak increase of memory while inside the ``with`` block (``increase``, bytes)."""

    def __init__(self, device: torch.device, known: Any = ()) -> None:
        self.device = device
        self.known = list(known)
        self.method: str | None = None
        self.increase = 0
        self._base = 0
        self._module: Any = None
        self._tensors: _TensorMeter | None = None

    def __enter__(self) -> _PeakMeter:
        if self.device.type != "cpu":
            self._module = _accelerator_module(self.device)
            if self._module is not None:
                self._module.synchronize(self.device)
                self._base = self._module.memory_allocated(self.device)
                self._module.reset_peak_memory_stats(self.device)
                self.method = f"{self.device.type} max_memory_allocated"
            return self
        self._tensors = _TensorMeter()
        self._tensors.known(self.known)
        self._tensors.__enter__()
        self.method = "peak of the live tensor storages"
        return self

    def __exit__(self, *exc: object) -> None:
        if self._tensors is not None:
            self._tensors.__exit__(*exc)
            self.increase = self._tensors.peak
        elif self._module is not None:
            self._module.synchronize(self.device)
            self.increase = max(int(self._module.max_memory_allocated(self.device)) - self._base, 0)


@contextmanager
def _leaves_no_trace(model: nn.Module, device: torch.device) -> Iterator[None]:
    """Restore the model's buffers, mode and gradients, and every RNG, after the block."""
    buffers = [(b, b.detach().clone()) for b in model.buffers()]
    modes = [(m, m.training) for m in model.modules()]
    devices = [device] if device.type != "cpu" else []
    try:
        with torch.random.fork_rng(devices=devices, device_type=device.type if devices else "cuda"):
            yield
    finally:
        with torch.no_grad():
            for buffer, saved in buffers:
                buffer.copy_(saved)
        for module, training in modes:
            module.training = training
        for p in model.parameters():
            p.grad = None


def _probe(
    model: nn.Module,
    image_size: tuple[int, int],
    iters: int,
    device: torch.device,
    amp_dtype: torch.dtype | None,
    freeze_bn: bool,
) -> tuple[int, str] | None:
    generator = torch.Generator().manual_seed(0)
    height, width = image_size
    left = torch.rand((1, 3, height, width), generator=generator).to(device)
    right = torch.rand((1, 3, height, width), generator=generator).to(device)
    with _leaves_no_trace(model, device):
        model.train()
        if freeze_bn:
            for module in model.modules():
                if isinstance(module, nn.modules.batchnorm._BatchNorm):
                    module.eval()
        autocast = torch.autocast(device.type, dtype=amp_dtype) if amp_dtype is not None else nullcontext()
        known = [*model.parameters(), *model.buffers(), left, right]
        with _PeakMeter(device, known) as meter:
            if meter.method is not None:
                with autocast:
                    out = model(left, right, iters=iters)
                sequence = list(getattr(out, "sequence", None) or []) or [out.disparity]
                loss = sum(p.float().mean() for p in sequence)
                assert isinstance(loss, torch.Tensor)
                if loss.requires_grad:
                    loss.backward()
                del out, sequence, loss
    return None if meter.method is None else (meter.increase, meter.method)


def estimate_step_memory(
    model: nn.Module,
    *,
    batch: int,
    image_size: tuple[int, int],
    iters: int,
    device: torch.device | str = "cpu",
    amp_dtype: torch.dtype | None = None,
    freeze_bn: bool = True,
    optimizer_state_allocated: bool = False,
) -> MemoryEstimate | None:
    """Estimate the memory of one training step at ``batch`` from a measured probe at batch 1.

    See the module notes for the method. The model is left as it was (buffers, modes, gradients, RNGs).

    Args:
        model: the model to train (not wrapped in ``DistributedDataParallel``), on ``device``.
        batch: this process's batch.
        image_size: ``(H, W)`` of the training inputs.
        iters: update iterations in training.
        device: where the step runs.
        amp_dtype: the autocast dtype of the run (``None``: fp32).
        freeze_bn: whether batch norm is frozen in training.
        optimizer_state_allocated: AdamW's moments already exist (restored from a checkpoint).

    Returns:
        The [`MemoryEstimate`][kstereo.training.memory.MemoryEstimate], or ``None`` where the probe cannot be measured.

    Examples:
        >>> from kstereo.types import StereoOutput
        >>> class Toy(nn.Module):
        ...     def __init__(self):
        ...         super().__init__()
        ...         self.conv = nn.Conv2d(6, 1, 3, padding=1)
        ...     def forward(self, left, right, iters=1):
        ...         d = self.conv(torch.cat([left, right], 1))
        ...         return StereoOutput(d, [d] * iters, iters, d)
        >>> est = estimate_step_memory(Toy(), batch=4, image_size=(64, 128), iters=2)
        >>> est is None or (est.need > est.scaled >= est.fixed > 0)
        True
    """
    device = torch.device(device)
    measured = _probe(model, image_size, iters, device, amp_dtype, freeze_bn)
    if measured is None:
        return None
    probe, method = measured
    params = [p for p in model.parameters() if p.requires_grad]
    param_bytes = sum(p.numel() * p.element_size() for p in params)
    optimizer = param_bytes if optimizer_state_allocated else 3 * param_bytes
    return MemoryEstimate(
        probe=probe,
        per_sample=max(probe - param_bytes, 0),
        fixed=param_bytes + optimizer,
        batch=batch,
        method=method,
        image_size=(int(image_size[0]), int(image_size[1])),
        iters=iters,
    )


def check_step_memory(
    estimate: MemoryEstimate,
    available: tuple[int, str] | None,
    *,
    batch_size: int,
    crop_size: tuple[int, int],
    train_iters: int,
    processes_sharing: int = 1,
    lower_bound: bool = False,
) -> None:
    """Refuse an estimate that exceeds the available memory, saying what to lower.

    Args:
        estimate: from [`estimate_step_memory`][kstereo.training.memory.estimate_step_memory].
        available: from [`available_memory`][kstereo.training.memory.available_memory] (``None``: unknown, nothing is
            refused).
        batch_size: the run's global batch size, for the message.
        crop_size: the run's crop, for the message.
        train_iters: the run's iterations, for the message.
        processes_sharing: processes of this run sharing that memory (on one host's CPU).
        lower_bound: ``estimate`` was made with fewer iterations than the run's (memory only grows
            with them): it is compared without the margin and reported as "at least".

    Raises:
        InsufficientMemoryError: when ``estimate.need`` exceeds the available memory (per process).

    Examples:
        >>> est = MemoryEstimate(2**30, 2**30, 0, 8, "peak RSS", (320, 736), 22)
        >>> try:
        ...     check_step_memory(est, (4 * 2**30, "MemAvailable"), batch_size=8, crop_size=(320, 736), train_iters=22)
        ... except InsufficientMemoryError as err:
        ...     print(str(err).split(" (")[0])
        the first training step needs about 10.1 GiB but 4.0 GiB is available
    """
    if available is None:
        return
    free, source = available
    share = free // max(processes_sharing, 1)
    need = estimate.scaled if lower_bound else estimate.need
    if need <= share:
        return
    per_process = f" per process ({processes_sharing} on this host)" if processes_sharing > 1 else ""
    height, width = estimate.image_size
    amount = f"at least {format_bytes(need)}" if lower_bound else f"about {format_bytes(need)}"
    margin = "already without the margin" if lower_bound else f"with a {MARGIN:g}x margin"
    raise InsufficientMemoryError(
        f"the first training step needs {amount}{per_process} but "
        f"{format_bytes(share)} is available ({source}): estimated from one forward and backward pass at "
        f"batch 1 on {height}x{width} with {estimate.iters} iteration{'s' if estimate.iters != 1 else ''} "
        f"({format_bytes(estimate.per_sample)} "
        f"per sample, measured as the {estimate.method}) x batch {estimate.batch} + "
        f"{format_bytes(estimate.fixed)} of gradients and AdamW state, {margin}. Lower the "
        f"batch size (--batch-size, now {batch_size}), the crop (--crop, now {crop_size[0]} {crop_size[1]}) or "
        f"the iterations (--iters, now {train_iters}), or skip this check with --no-memory-check"
    )
