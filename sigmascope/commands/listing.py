"""``sigmascope list``: every registered landscape and optimizer."""

from __future__ import annotations

NAME = "list"
HELP = "list every registered landscape and optimizer"


def add_arguments(parser) -> None:
    parser.add_argument("landscape", nargs="?", metavar="SPEC",
                        help="show what one landscape takes: gym:, jax:, a built-in name (its --landscape-args)")


def extras(args) -> list[str]:
    return []


def run(args) -> int:
    from sigmascope import landscapes
    from sigmascope.optimizers import registry

    if getattr(args, "landscape", None):
        from sigmascope.landscapes.arguments import spec_lines

        print("\n".join(spec_lines(args.landscape)))
        return 0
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
    print("  and by reference: module:attribute, gym:ENV_ID, jax:ENV_ID (their arguments: sigmascope list gym:)")
    print("optimizers:")
    aliases = {v: k for k, v in registry.ALIASES.items()}
    for name in registry.names():
        alias = f" (alias {aliases[name]})" if name in aliases else ""
        print(f"  {name:18s} {registry.description(name)}{alias}")
    _list_plugins(registry)
    return 0


def _list_plugins(registry) -> None:
    """The optimizers of installed packages, loaded to show each one's description; one that
    cannot be used is one line on stderr, and the others are listed all the same."""
    import sys

    loaded, problems = registry.plugins()
    if loaded:
        print("optimizers of installed packages (entry points):")
    for name, cls in sorted(loaded.items()):
        print(f"  {name:18s} {cls.description}")
    for problem in problems:
        print(f"sigmascope: warning: {problem}", file=sys.stderr)
