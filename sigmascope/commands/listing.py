"""``sigmascope list``: every registered landscape and optimizer."""

from __future__ import annotations

NAME = "list"
HELP = "list every registered landscape and optimizer"


def add_arguments(parser) -> None:
    pass


def extras(args) -> list[str]:
    return []


def run(args) -> int:
    from sigmascope import landscapes
    from sigmascope.optimizers import registry

    print("landscapes:")
    for name in landscapes.names():
        tags = ", ".join(sorted(landscapes.tags(name)))
        print(f"  {name:18s} {landscapes.describe(name)}  [{tags}]")
    from sigmascope.landscapes.references import entry_point_names

    installed = entry_point_names()
    if installed:
        print("landscapes of installed packages (entry points):")
        for name in installed:
            print(f"  {name}")
    print("  and by reference: module:attribute, gym:ENV_ID, jax:ENV_ID (sigmascope run --help)")
    print("optimizers:")
    aliases = {v: k for k, v in registry.ALIASES.items()}
    for name in registry.names():
        alias = f" (alias {aliases[name]})" if name in aliases else ""
        print(f"  {name:18s} {registry.description(name)}{alias}")
    return 0
