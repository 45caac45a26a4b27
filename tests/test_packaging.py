"""The package keeps to its ecosystem's conventions: ard_pp-prefixed import names only, no prints in
the library, the proto inside the package, grpcio-tools only for development."""

import os
import re
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def pyproject() -> dict:
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as handle:
        return tomllib.load(handle)


def test_every_installed_package_is_ard_pp_prefixed():
    settings = pyproject()["tool"]["setuptools"]
    assert all(name == "ard_pp" or name.startswith(("ard_pp.", "ard_pp_")) for name in settings["packages"])
    assert settings["package-dir"] == {"ard_pp_service": "service", "ard_pp_studio": "studio"}
    assert "ard/v1/*.proto" in settings["package-data"]["ard_pp_service"]


def test_code_generation_is_not_a_runtime_dependency():
    project = pyproject()["project"]
    assert not any(d.startswith("grpcio-tools") for d in project["dependencies"])
    assert any(d.startswith("grpcio-tools") for d in project["optional-dependencies"]["dev"])
    floors = dict(re.match(r"([\w-]+)>=([\d.]+)", d).groups() for d in project["dependencies"])
    assert {"grpcio", "protobuf"} <= set(floors)  # the generated code checks both at import


def test_the_library_logs_instead_of_printing():
    offenders = []
    for folder, _, files in os.walk(os.path.join(ROOT, "ard_pp")):
        for name in files:
            if not name.endswith(".py") or name == "cli.py":  # the command line prints by design
                continue
            with open(os.path.join(folder, name)) as handle:
                for number, line in enumerate(handle, 1):
                    if re.match(r"\s*print\(", line):
                        offenders.append(f"{name}:{number}")
    assert not offenders


def test_the_library_leaves_the_wire_and_its_schemas_to_the_service():
    # ard_pp is the science: grpc, protobuf and pydantic stay in ard_pp_service (service/).
    offenders = []
    for folder, _, files in os.walk(os.path.join(ROOT, "ard_pp")):
        for name in (n for n in files if n.endswith(".py")):
            with open(os.path.join(folder, name)) as handle:
                for number, line in enumerate(handle, 1):
                    if re.match(r"\s*(from|import)\s+(grpc|google\.protobuf|pydantic)\b", line):
                        offenders.append(f"{name}:{number}: {line.strip()}")
    assert not offenders
