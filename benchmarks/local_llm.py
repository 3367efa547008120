"""The local planner on real highway scenes: decisions, latency and prompt-cache reuse.

Asks the local model (``make_planner("local")``) for one decision on each of a few real
highway-env scenes, in one run (so memory grows and the server's prompt cache works as
in an episode), and prints each decision and the medians over decisions 2.. (the first
has nothing cached). ``--layout paper`` puts every section back into the user message,
in the order of the paper's Fig. 3, to measure what the stable prefix buys::

    python -m benchmarks.local_llm                    # SmolLM2, the stable-prefix prompt
    python -m benchmarks.local_llm --layout paper     # the paper's order
    python -m benchmarks.local_llm --model gemma3-270m

The server runs on the cores this process is not pinned to (``--cpus`` pins this one
first; default ``first``, so on two cores the server has the other).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

#: The paper's order, everything in the user message (the layout before the stable prefix).
PAPER_LAYOUT = {
    "prefix.txt": "$system\n",
    "user.txt": "$instruction\n\n$observation\n\n$image\n\n$memory\n\n$feedback\n\n$menu\n\n"
    "$safety\n\n$format\n\n$cot\n",
}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", default="smollm2")
    p.add_argument("--gguf", default=None)
    p.add_argument("--layout", choices=("stable", "paper"), default="stable")
    p.add_argument("--seeds", type=int, nargs="+", default=list(range(100, 108)))
    p.add_argument("--threads", type=int, default=1, help="server threads (1)")
    p.add_argument(
        "--reasoning-chars",
        type=int,
        default=None,
        help="bound on the reply's reasoning (default: the local planner's, 300)",
    )
    p.add_argument("--cpus", default="first", help="cores for this process (first)")
    return p.parse_args(argv)


def scenes(seeds: list[int], steps: int = 10) -> list:
    """Real observations: each seed's scene after ``steps`` straight control steps."""
    from mpcbuilder.driving.envs import HighwayAdapter, HighwayConfig

    adapter = HighwayAdapter(HighwayConfig(render=False))
    out = []
    for seed in seeds:
        obs = adapter.reset(seed)
        for _ in range(steps):
            obs, _ = adapter.step(0.0, 0.0)
        out.append(obs)
    adapter.close()
    return out


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    from mpcbuilder.runtime import use_cpus

    use_cpus(args.cpus)
    from planner import make_planner

    observations = scenes(args.seeds)
    with tempfile.TemporaryDirectory() as tmp:
        templates = None
        if args.layout == "paper":
            for name, text in PAPER_LAYOUT.items():
                (Path(tmp) / name).write_text(text)
            templates = tmp
        extra = {} if args.reasoning_chars is None else {"reasoning_chars": args.reasoning_chars}
        with make_planner(
            "local",
            model=args.model,
            gguf=args.gguf,
            threads=args.threads,
            templates=templates,
            **extra,
        ) as planner:
            rows = []
            for obs in observations:
                d = planner.plan(obs, None)
                i = d.info
                rows.append(i)
                print(
                    f"t={obs.time:.1f} lane {obs.ego_lane}: {d.command.value:<10} "
                    f"{i['latency_s']:5.2f} s  prompt {i['prompt_tokens']} "
                    f"(cached {i.get('cached_tokens', 0)})  completion "
                    f"{i['completion_tokens']}  {i.get('failure') or ''}  "
                    f"{d.rationale[:80]!r}",
                    flush=True,
                )
    later = rows[1:]
    cached = sum(r.get("cached_tokens", 0) for r in later)
    prompt = sum(r["prompt_tokens"] for r in later)
    print(
        f"{args.model}, {args.layout} layout, decisions 2-{len(rows)}: median "
        f"{statistics.median(r['latency_s'] for r in later):.2f} s per decision, "
        f"{100 * cached / max(prompt, 1):.0f} % of the prompt tokens from the cache, "
        f"median completion {statistics.median(r['completion_tokens'] for r in later):.0f} "
        "tokens"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
