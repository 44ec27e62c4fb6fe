"""``compile_update``: the hand-written update under ``torch.compile``, one compiled function per input shape.

torch._dynamo keeps a function's compiled entries on its code object and stops compiling it past
``recompile_limit`` (8): the shapes after that run eagerly with one log line and no error. Two things
made the compiled update reach that limit on a mix of worlds:

- every compiled update of a process was one code object to dynamo: :meth:`~.fused.FusedGraphs.loss_and_grad`
  is wrapped by ``torch.no_grad()``'s decorator, which dynamo does not trace from the top, so ``torch.compile``
  puts it behind ``torch._dynamo.external_utils.wrap_inline``, whose one ``inner`` code object all such
  compiles share: the padded minibatch's shapes, every bucket shape (:mod:`.buckets`) and every
  :class:`~.updates.Updater` of the process counted against one limit of 8;
- a bucket is a view into the reordered minibatch (:func:`~.buckets.bucketed_loss_and_grad`), at storage
  offset 0 when it is the first bucket and further in otherwise: with its batch dim dynamic dynamo
  specialises the offset (0 against >= 2), so a shape met in both places compiled twice.

:class:`CompiledUpdate` gives every shape its own ``torch.compile`` (``isolate_recompiles=True``: its own
entries and limit) with a limit of :data:`ENTRIES_PER_SHAPE` (a padded minibatch) or
:data:`ENTRIES_PER_BUCKET_SHAPE` (a bucket: inductor may split its dynamic batch size at a threshold) and
``fullgraph=True``, so a compile beyond it raises instead of falling back silently, and
:meth:`CompiledUpdate.bucket` copies a bucket's views into tensors of their own (offset 0, contiguous; the
eager buckets stay views, no copy on the default path). The compiled entries of an update are then bounded:
at most :data:`MAX_COMPILED_BUCKET_SHAPES` bucket shapes, each with at most
:data:`ENTRIES_PER_BUCKET_SHAPE` entries, plus one per padded minibatch shape (its obstacle-node slots are a multiple of
:data:`~.fused.OBSTACLE_SLOT_STEP`, so at most ``1 + ceil(O / OBSTACLE_SLOT_STEP)`` of them for O edge
slots of the memory).

Run eagerly, by decision (the same function, so the same numbers): a padded minibatch of another size
than the training's batch (the last IL minibatch: each size would compile again), a bucket of one sample
(dynamo specialises size 1: a second entry of its shape), the bucket shapes met after the first
:data:`MAX_COMPILED_BUCKET_SHAPES` (each compile costs minutes of CPU with inductor; the mixes this was
written for have 4 to 6), and a shape whose compiled entry's guards failed anyway (with a warning naming
the shape: a guard not foreseen here). A compile error (no C++ compiler, an inductor bug) warns once and
every update from there on runs eagerly.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import torch
from torch._dynamo.exc import FailOnRecompileLimitHit

__all__ = ["ENTRIES_PER_BUCKET_SHAPE", "ENTRIES_PER_SHAPE", "MAX_COMPILED_BUCKET_SHAPES", "CompiledUpdate", "ShapeKey"]

#: Compiled bucket shapes per update (the first ones met); later shapes run eagerly (see the module docstring).
MAX_COMPILED_BUCKET_SHAPES = 6
#: Compiled entries of a padded minibatch's function: it has one size (the training's batch), so one
#: entry serves every call of the shape.
ENTRIES_PER_SHAPE = 1
#: Compiled entries of a bucket shape's function. Its batch dim B is dynamic from the first call, but
#: inductor's C++ code generation guards B where a tensor's element count crosses a threshold (seen on a
#: generalist run: ``75*B <= 4096`` for the (B, 15, 5) humans, whether a reduction uses its accumulation
#: helper), so a shape can need one entry on each side of each such threshold: one per input size (humans,
#: obstacle nodes) that crosses it within the batch sizes met, a few at most.
ENTRIES_PER_BUCKET_SHAPE = 4

#: ("padded" or "bucket", human slots, obstacle-node slots) of one compiled function
ShapeKey = tuple[str, int, int]
Losses = tuple[torch.Tensor, torch.Tensor]


def _own(t: torch.Tensor | None) -> torch.Tensor | None:
    """``t`` as a tensor of its own: contiguous at storage offset 0 (a copy where it is a view further in)."""
    if t is None or (t.storage_offset() == 0 and t.is_contiguous()):
        return t
    return t.clone(memory_format=torch.contiguous_format)


class CompiledUpdate:
    """``loss_and_grad`` (:meth:`~.fused.FusedGraphs.loss_and_grad` or the LM-SARL one) compiled once per
    input shape, each shape its own ``torch.compile`` with at most :data:`ENTRIES_PER_SHAPE` entries.

    :meth:`padded` takes a whole minibatch of the training's batch size (static shapes), :meth:`bucket`
    one bucket of it (its batch dim dynamic); both return ``loss_and_grad``'s result for its arguments.
    ``max_bucket_shapes``: how many bucket shapes are compiled (the first ones met; later ones run
    eagerly); ``backend``: torch.compile's (``"inductor"``; tests count compiles with a backend of their own).
    """

    def __init__(self, loss_and_grad: Callable[..., Losses], max_bucket_shapes: int = MAX_COMPILED_BUCKET_SHAPES,
                 backend: str | Callable = "inductor") -> None:
        if isinstance(max_bucket_shapes, bool) or not isinstance(max_bucket_shapes, int) or max_bucket_shapes < 0:
            raise ValueError(f"CompiledUpdate: max_bucket_shapes must be an int >= 0, got {max_bucket_shapes!r}")
        if not (isinstance(backend, str) or callable(backend)):
            raise ValueError(f"CompiledUpdate: backend must be a torch.compile backend (a name or callable), "
                             f"got {backend!r}")
        self._eager = loss_and_grad
        self.max_bucket_shapes = max_bucket_shapes
        self._backend = backend
        #: the compiled function of every shape compiled so far
        self._compiled: dict[ShapeKey, Callable[..., Losses]] = {}
        #: the shapes that run eagerly and why (see the module docstring)
        self.eager_shapes: dict[ShapeKey, str] = {}
        #: a compile failed: every update from then on runs eagerly
        self.failed = False

    @property
    def compiled_shapes(self) -> list[ShapeKey]:
        """The shapes compiled so far, in the order met."""
        return list(self._compiled)

    @property
    def bucket_shapes(self) -> set[tuple[int, int]]:
        """The (human slots, obstacle-node slots) of the buckets compiled so far."""
        return {(h, e) for kind, h, e in self._compiled if kind == "bucket"}

    def padded(self, *args) -> Losses:
        """``loss_and_grad(*args)`` of a whole minibatch, compiled for its shape."""
        return self._call(self._key("padded", args), args)

    def bucket(self, *args) -> Losses:
        """``loss_and_grad(*args)`` of one bucket, compiled for its (humans, edges) shape with the batch
        dim dynamic; a bucket of one sample and the shapes beyond ``max_bucket_shapes`` run eagerly."""
        key = self._key("bucket", args)
        if args[0].shape[0] < 2:  # size 1 would be specialised: a second entry of the shape
            return self._eager(*args)
        if key not in self._compiled and key not in self.eager_shapes and \
                len(self.bucket_shapes) >= self.max_bucket_shapes:
            self.eager_shapes[key] = f"beyond the first {self.max_bucket_shapes} bucket shapes"
        if key in self.eager_shapes:
            return self._call(key, args)
        robot, humans, mask, target, next_humans, weight, nodes, *norms = args
        robot, humans, mask, target, next_humans = map(_own, (robot, humans, mask, target, next_humans))
        nodes = None if nodes is None else (_own(nodes[0]), _own(nodes[1]))
        for t in (robot, humans, mask, target, next_humans, *(nodes or ())):
            if t is not None:
                torch._dynamo.maybe_mark_dynamic(t, 0)
        return self._call(key, (robot, humans, mask, target, next_humans, weight, nodes, *norms))

    @staticmethod
    def _key(kind: str, args: tuple) -> ShapeKey:
        nodes = args[6] if len(args) > 6 else None
        return kind, int(args[1].shape[1]), 0 if nodes is None else int(nodes[0].shape[1])

    def _call(self, key: ShapeKey, args: tuple) -> Losses:
        if self.failed or key in self.eager_shapes:
            return self._eager(*args)
        fn = self._compiled.get(key)
        if fn is None:
            # dynamic=False: only the dims marked dynamic (a bucket's batch) are symbolic
            fn = self._compiled[key] = torch.compile(
                self._eager, dynamic=False, fullgraph=True, backend=self._backend,
                isolate_recompiles=True,
                recompile_limit=ENTRIES_PER_BUCKET_SHAPE if key[0] == "bucket" else ENTRIES_PER_SHAPE)
        try:
            with torch.no_grad():  # one grad mode at every call: a change would compile again
                return fn(*args)
        except FailOnRecompileLimitHit:
            limit = ENTRIES_PER_BUCKET_SHAPE if key[0] == "bucket" else ENTRIES_PER_SHAPE
            entries = "1 entry" if limit == 1 else f"{limit} entries"
            self.eager_shapes[key] = "its compiled entries' guards failed (TORCH_LOGS=recompiles names them)"
            warnings.warn(f"compile_update: the {key[0]} shape of {key[1]} human and {key[2]} obstacle-node slots "
                          f"would compile past its {entries}; it runs eagerly from here on", RuntimeWarning,
                          stacklevel=3)
            return self._eager(*args)
        except Exception as e:  # noqa: BLE001 - inductor raises many kinds (compiler missing, codegen, ...)
            cause = getattr(e, "inner_exception", None) or e  # the backend's own error, not dynamo's wrapper
            reason = " ".join(f"{type(cause).__name__}: {cause}".split())  # one line
            warnings.warn(f"compile_update: torch.compile of the update failed ({reason}); the updates run eagerly",
                          RuntimeWarning, stacklevel=3)
            self.failed = True
            return self._eager(*args)
