"""The ard.v1 gRPC service, installed as `ard_pp_service`: the only code that knows grpc, protobuf,
pydantic and storage.

Modules: `app` (the `ard serve` command line), `server` (assembly: servicers, health, reflection,
compilation cache, warm-up), `handlers` (thin RPC methods and status codes), `errors` (one
exception per status code), `schemas` (validated request models), `enums` (wire enums <-> names),
`convert` (wire <-> schema <-> library, reply formatting), `configs` (spec -> library config),
`checks` (requests against the session's world, before planning), `sessions` (compute scheduling,
locks, durability), `snapshots` (design-state snapshots), `storage` (SQLite), `worlds` (installed and
allowed remote worlds), `remote_world` (a World over the WorldService; with `remote_settings`,
`remote_calls`, `remote_description`, `remote_connection`, `remote_plan`), `world_server` and
`world_cli` (`ard world serve`), `client` (a Python client), `export_cli` (`ard export`, a
session's reward card), `launcher` (start servers from tests
and scripts). Generated code lives in `ard_pp_service.ard.v1`.
"""
