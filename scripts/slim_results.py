"""Move committed evals to the light layout, adding the actor's SHA-256 where the checkpoint is at hand.

    python scripts/slim_results.py $(git ls-files '*eval*.json')

Each eval JSON is read (rows inline or not), and when the checkpoint it names is here (or beside the
eval, for a moved run) with the SHA-256 it recorded, ``actor_sha256`` of that checkpoint is added, so
the eval stays matched (``reproduce`` reuses it) once the folder ships its ``policy.pt`` instead. It is
then written by ``save_results`` (summary + gzipped rows) and read back: the script stops unless the
result is the same dict.
"""

import hashlib
import sys
from pathlib import Path

from clothfling.eval.results import read_results, save_results
from clothfling.rl.checkpoint import actor_sha256, load_checkpoint


def checked_actor_sha(result: dict, folder: Path) -> str | None:
    """``actor_sha256`` of the checkpoint the eval names (at its recorded path, or under the same name in
    the eval's own folder, where moved runs now live), if it is here and its bytes match the SHA-256
    the eval recorded; None when the eval recorded none (then it was never reusable anyway)."""
    recorded = result.get("checkpoint_sha256")
    named = Path(result.get("checkpoint") or "")
    for ckpt in (named, folder / named.name):
        if recorded and ckpt.is_file() and hashlib.sha256(ckpt.read_bytes()).hexdigest() == recorded:
            return actor_sha256(load_checkpoint(ckpt, "cpu", actor_only=True))
    return None


def main() -> None:
    for name in sys.argv[1:]:
        path = Path(name)
        before = read_results(path)
        sha = before.get("actor_sha256") or checked_actor_sha(before, path.parent)
        after = before | ({"actor_sha256": sha} if sha else {})
        save_results(after, path)
        assert read_results(path) == after, path
        print(f"{path}: {'actor_sha256 added' if sha and 'actor_sha256' not in before else 'kept'}")


if __name__ == "__main__":
    main()
