"""The ard.v1 gRPC service: the only code that knows grpc, protobuf, pydantic and storage.

Modules: `app` (assembly and `ard serve`), `handlers` (thin RPC methods), `schemas` (validated
request models), `convert` (wire <-> schema <-> library), `sessions` (compute and locking),
`storage` (SQLite), `client` (a Python client helper). Generated code lives in `ard_pp_service.ard.v1`.
"""
