# buf (https://buf.build) settings of the wire contract: `buf lint` and `buf breaking` run in the tests
# (tests/rpc/test_security_and_clients.py) with the buf of clients/node's devDependencies.
version: v2
modules:
  - path: protos
lint:
  use:
    - STANDARD
breaking:
  use:
    - FILE
