"""How hard the suite measures: the :class:`Settings` presets and the implementations' names."""

from __future__ import annotations

import dataclasses

LIBRARY = "mpcbuilder"
PEERS = ("jax_fused", "numpy", "pytorch_mppi", "torch_compile")
#: Timed in alternation at each point (see :func:`time_interleaved`): the ratio that
#: measures the abstraction's cost.
INTERLEAVED = (LIBRARY, "jax_fused")


@dataclasses.dataclass(frozen=True)
class Settings:
    """How hard the suite measures; :data:`QUICK` and :data:`FULL` are the two presets."""

    quick: bool
    warmup: int
    min_reps: int
    max_reps: int
    min_time_s: float
    max_time_s: float
    ks: tuple[int, ...]
    iocp_ks: tuple[int, ...]
    scale_k: int
    ns: tuple[int, ...]
    slots: tuple[int, ...]
    breakdown_k: int
    recompile_k: int
    recompile_steps: int
    shooting_steps: int
    torch_compile_ks: tuple[int, ...]
    scaling_peers: tuple[str, ...]


QUICK = Settings(
    quick=True,
    warmup=2,
    min_reps=5,
    max_reps=300,
    min_time_s=0.15,
    max_time_s=0.6,
    ks=(1024, 4096),
    iocp_ks=(1024,),
    scale_k=1024,
    ns=(10, 20, 40),
    slots=(0, 6, 12),
    breakdown_k=1024,
    recompile_k=256,
    recompile_steps=12,
    shooting_steps=3,
    torch_compile_ks=(),
    # Compiles dominate --quick: the scaling points off the paper point run the library only.
    scaling_peers=(),
)
FULL = Settings(
    quick=False,
    warmup=5,
    min_reps=30,
    max_reps=5000,
    min_time_s=1.0,
    max_time_s=4.0,
    ks=(256, 1024, 4096, 16384),
    iocp_ks=(1024, 4096),
    scale_k=4096,
    ns=(10, 20, 40, 80),
    slots=(0, 2, 6, 12, 24),
    breakdown_k=4096,
    recompile_k=1024,
    recompile_steps=40,
    shooting_steps=10,
    torch_compile_ks=(1024, 4096, 16384),
    scaling_peers=("jax_fused",),
)
