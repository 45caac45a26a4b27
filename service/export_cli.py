"""`ard export SESSION`: write a session's reward card (docs/reward-card.md) from a running service.

    ard export SESSION [--target HOST:PORT] [--out DIR] [--token T] [--tls-ca FILE]

Writes DIR/reward_card.json and the posterior's netCDF file it names (DIR/posterior.nc), and
prints the recommended weights. Flags have environment variables: ARD_TARGET, ARD_TOKEN,
ARD_TLS_CA. Exit status 1 when the service refuses (its status code and message are printed).
"""

from __future__ import annotations

import argparse
import os
import sys

DEFAULT_TARGET = "127.0.0.1:50051"


def build_parser() -> argparse.ArgumentParser:
    env = os.environ
    parser = argparse.ArgumentParser(
        prog="ard export",
        description="Write a session's reward card (reward_card.json) and its posterior draws (netCDF) into a folder.",
    )
    parser.add_argument("session", metavar="SESSION", help="the session id")
    parser.add_argument(
        "--target",
        default=env.get("ARD_TARGET", DEFAULT_TARGET),
        metavar="HOST:PORT",
        help=f"a running `ard serve` (default $ARD_TARGET or {DEFAULT_TARGET})",
    )
    parser.add_argument("--out", default=None, metavar="DIR", help="the folder to write (default out/card-SESSION)")
    parser.add_argument("--token", default=env.get("ARD_TOKEN"), help="bearer token of the service")
    parser.add_argument("--tls-ca", default=env.get("ARD_TLS_CA"), metavar="FILE", help="PEM roots: TLS to the service")
    parser.add_argument("--timeout", type=float, default=300.0, help="deadline of the call in seconds (default 300)")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)  # --help answers without grpc
    if args.timeout <= 0:
        parser.error(f"--timeout must be positive, got {args.timeout}")
    import grpc

    from ard_pp_service.client import ArdClient

    roots = None
    if args.tls_ca:
        with open(args.tls_ca, "rb") as handle:
            roots = handle.read()
    out = args.out or os.path.join("out", f"card-{args.session}")
    with ArdClient(args.target, token=args.token, root_certificates=roots) as client:
        try:
            card = client.export_reward_card(args.session, out, timeout=args.timeout)
        except grpc.RpcError as error:
            sys.stderr.write(f"error: {error.code().name}: {error.details()}\n")
            return 1
    path = os.path.join(out, "reward_card.json")
    sys.stdout.write(
        f"wrote {path} and {os.path.join(out, card.posterior.samples.file)} "
        f"(session {card.session_id}, version {card.session_version}, world {card.world.name})\n"
    )
    probability = round(card.interval.probability * 100)
    sys.stdout.write(f"{'feature':<16} {'mean':>12} {'MAP':>12}  {probability}% interval\n")
    for row in card.weights:
        sys.stdout.write(
            f"{row.feature:<16} {row.mean:>12.4g} {row.map:>12.4g}  [{row.interval_low:.4g}, {row.interval_high:.4g}]\n"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
