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
        print("\n".join(_spec_lines(args.landscape)))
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
    print("  and by reference: module:attribute, gym:ENV_ID, jax:ENV_ID, gymnax:ENV_ID\n"
          "  (their arguments: sigmascope list gym:, list jax:, list gymnax:)")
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


def _spec_lines(spec: str) -> list[str]:
    """``sigmascope list SPEC``: what ``spec`` is and the arguments it takes (the declared table of
    its kind, ``landscapes.arguments``). Imports nothing the spec names: a ``module:attribute``'s
    arguments are its own function's."""
    from sigmascope import landscapes
    from sigmascope.landscapes import arguments
    from sigmascope.landscapes.references import entry_point_names

    kind = arguments.kind_of(spec)
    if kind is not None:
        return arguments.lines(kind)
    if spec in landscapes.names():
        return [f"{spec}: {landscapes.describe(spec)}  [{', '.join(sorted(landscapes.tags(spec)))}]",
                "  takes no arguments (its variants are landscapes of their own names: sigmascope list)"]
    if ":" in spec or spec in entry_point_names():
        return [f"{spec}: your own landscape; --landscape-args JSON are the keyword arguments of the function it "
                "names (sigmascope imports no code to list them)"]
    raise landscapes.UnknownNameError("landscape", spec, landscapes.names() + list(arguments.KINDS)
                                      + entry_point_names())
