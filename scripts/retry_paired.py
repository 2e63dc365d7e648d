"""The retry arm (``POLICY?retry=S``) against its plain policy on validation-pool episodes, running the retry arm only
where the two can differ (scenarios/dataset/retry_pairing.py).

    python scripts/retry_paired.py vla:checkpoints/forceu-vla+pool-dagger --stall 20 --indices 154-199 \
        --plain-record out/select-recipe/vla_checkpoints_forceu-vla_pool-dagger-e0fa6254.json --out out/retry-paired
"""

import argparse
import json
import sys

from scenarios.dataset.retry_pairing import retry_paired
from scenarios.protocol.collection import parse_index_list
from twin.errors import ForceuError

FIELDS = ("success", "duration_s", "force_peak_n", "force_in_band_frac")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("policy", help="the plain policy, e.g. vla:checkpoints/forceu-vla+pool-dagger")
    parser.add_argument("--stall", type=float, default=20.0, help="the retry arm's stall time in contact [s]")
    parser.add_argument("--indices", required=True, help="validation episodes of the layout, e.g. 154-199")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--layout", default="stratified")
    parser.add_argument("--plain-record", default=None,
                        help="a selection's outcome file of the plain policy, run on this same code")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    try:
        indices = parse_index_list(args.indices, what="episode")
        plain = None
        if args.plain_record:
            stored = json.loads(open(args.plain_record).read())
            plain = {i: {"success": bool(stored["outcomes"][i]), **{f: stored[f][i] for f in FIELDS[1:]}}
                     for i in indices}
        summary = retry_paired(args.policy, args.stall, indices, args.out, args.episodes, args.layout, plain)
    except (ForceuError, OSError, KeyError, IndexError, ValueError) as exc:
        print(f"retry_paired: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
