"""Kill/resume soak of ``build-cache`` (outside CI): SIGKILL at random points, resume, compare.

Usage: ``python -m bench.soak --rounds 20 [--scenes 3000] [--workers 2] [--seed 0]``.

A synthetic dataset is generated once (in ``--work``, reused between runs) and built cleanly once
through the CLI; that build is the reference and its duration T scales the kill delays. Each round
then starts from an empty cache root and runs ``ftgn-prep build-cache`` 1-3 times, each run
SIGKILLed (the whole process group: main process and workers) either after a random delay in
(0, T) or as soon as a random number of shards is finished, and finally once to completion. The
round passes when ``verify`` finds nothing and every file of the root (but the lock) is
byte-identical to the reference. Prints one row per round and exits 1 if any round failed.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from rich.console import Console
from rich.table import Table

from ftgn.pipeline.av1.synth import SynthConfig, write_dataset
from ftgn.pipeline.cache.verify.check import verify_cache

console = Console()


def digest_tree(root: Path) -> dict[str, str]:
    """sha256 of every file under a cache root but the locks, by relative path."""
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != ".lock"
    }


def finished_shards(root: Path) -> int:
    return len(list(root.glob("v-*/*/shard-*.zarr")))


def has_manifest(root: Path) -> bool:
    return bool(list(root.glob("v-*/manifest.json")))


@dataclass(kw_only=True)
class Soak:
    raw: Path
    workers: int
    scenes_per_shard: int

    def command(self, root: Path) -> list[str]:
        return [
            sys.executable, "-c", "from ftgn.cli.prep import main; main()", "build-cache",
            str(self.raw), "--maps", str(self.raw / "map_files"), "--cache", str(root),
            "--workers", str(self.workers), "--scenes-per-shard", str(self.scenes_per_shard),
        ]  # fmt: skip

    def run(self, root: Path) -> float:
        t0 = time.perf_counter()
        subprocess.run(self.command(root), check=True, stdout=subprocess.DEVNULL)
        return time.perf_counter() - t0

    def killed_run(self, root: Path, *, delay_s: float | None, after_shards: int | None) -> str:
        """One build, SIGKILLed after ``delay_s`` or once ``after_shards`` shards exist."""
        proc = subprocess.Popen(
            self.command(root), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True,
        )  # fmt: skip
        t0 = time.perf_counter()
        while proc.poll() is None:
            elapsed = time.perf_counter() - t0
            if delay_s is not None and elapsed >= delay_s:
                break
            if after_shards is not None and finished_shards(root) >= after_shards:
                break
            time.sleep(0.005)
        finished = proc.poll() is not None
        if not finished:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        when = f"{delay_s:.2f} s" if delay_s is not None else f"≥{after_shards} shards"
        state = "finished first" if finished else f"{finished_shards(root)} shards"
        return f"{when} → {state}{', manifest' if has_manifest(root) else ''}"


@dataclass(kw_only=True)
class RoundResult:
    index: int
    kills: list[str] = field(default_factory=list)
    resume_s: float = 0.0
    problems: list[str] = field(default_factory=list)
    identical: bool = False

    @property
    def ok(self) -> bool:
        return self.identical and not self.problems


def soak_round(
    soak: Soak, index: int, rng: random.Random, work: Path, reference: dict[str, str],
    clean_s: float, total_shards: int,
) -> RoundResult:  # fmt: skip
    root = work / f"round-{index:03d}"
    shutil.rmtree(root, ignore_errors=True)
    result = RoundResult(index=index)
    for _ in range(rng.randint(1, 3)):
        if rng.random() < 0.5:
            delay = rng.uniform(0.0, clean_s)
            result.kills.append(soak.killed_run(root, delay_s=delay, after_shards=None))
        else:
            k = rng.randint(1, total_shards)
            result.kills.append(soak.killed_run(root, delay_s=None, after_shards=k))
    result.resume_s = soak.run(root)
    result.problems = verify_cache(root)
    result.identical = digest_tree(root) == reference
    if result.ok:
        shutil.rmtree(root)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument("--scenes", type=int, default=3000, help="synthetic scenes")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--scenes-per-shard", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--work", type=Path, default=Path(".soak"))
    args = parser.parse_args()
    args.work.mkdir(exist_ok=True)
    raw = args.work / f"raw-{args.scenes}"
    if not (raw / "map_files").is_dir():
        console.print(f"generating {args.scenes} synthetic scenes in {raw} ...")
        write_dataset(raw, SynthConfig(scenes=args.scenes, seed=args.seed))
    soak = Soak(raw=raw, workers=args.workers, scenes_per_shard=args.scenes_per_shard)
    clean_root = args.work / "clean"
    shutil.rmtree(clean_root, ignore_errors=True)
    clean_s = soak.run(clean_root)
    reference = digest_tree(clean_root)
    if verify_cache(clean_root):
        raise SystemExit("the clean build does not verify")
    total = finished_shards(clean_root)
    console.print(f"clean build: {total} shards in {clean_s:.1f} s ({args.workers} workers)")

    table = Table(title=f"kill/resume soak: {args.rounds} rounds, seed {args.seed}")
    for col in ("round", "kills (when → state at the kill)", "resume s", "verify", "bytes"):
        table.add_column(col)
    results = []
    for i in range(args.rounds):
        rng = random.Random(args.seed * 1_000_003 + i)
        r = soak_round(soak, i, rng, args.work, reference, clean_s, total)
        results.append(r)
        table.add_row(
            str(i), "; ".join(r.kills), f"{r.resume_s:.1f}",
            "ok" if not r.problems else f"{len(r.problems)} problems",
            "identical" if r.identical else "DIFFER",
        )  # fmt: skip
        state = "ok" if r.ok else "FAILED"
        console.print(f"round {i}: {state} ({'; '.join(r.kills)})", highlight=False)
    console.print(table)
    failed = [r for r in results if not r.ok]
    kills = sum(len(r.kills) for r in results)
    console.print(f"{len(results) - len(failed)}/{len(results)} rounds ok, {kills} kills")
    for r in failed:
        for p in r.problems[:5]:
            console.print(f"  round {r.index}: {p}", highlight=False)
    raise SystemExit(1 if failed else 0)


if __name__ == "__main__":
    main()
