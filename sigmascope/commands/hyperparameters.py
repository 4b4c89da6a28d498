"""The ``sigmascope run`` flags of the optimizers' hyperparameters, generated from their
declarations (``optimizers.base.hyperparameter``): one flag per constructor argument any
registered optimizer exposes, its type from the field's, its help naming which optimizers take
it, what it means to each, and their defaults. A flag given to an optimizer that does not take
it is a usage error naming the flags that optimizer does take.

``--population`` is at most ``POPULATION_CAP`` candidates (``population``), and so is the batch
any optimizer asks for per iteration (``check_batch``: a GA's re-evaluations, DGS-ES's order
times the dimension): a run of 10^12 candidates is a typo or a crafted run.json, and JAX would
try to allocate it. The optimizers' own validation does not bound it (the Python API is theirs)."""

from __future__ import annotations

import dataclasses

from sigmascope.commands.common import UsageError, integer_in, number, positive_int

UPDATE_RULE_FIELDS = ("learning_rate", "momentum", "update")  # meaningless where uses_update_rule is False
POPULATION_CAP = 10**6  # candidates per iteration; the largest ES runs published use tens of thousands


def population(text: str) -> int:
    """--population: an integer in [1, POPULATION_CAP]."""
    return integer_in(text, 1, POPULATION_CAP, f"a population of 1 to {POPULATION_CAP:,} candidates "
                                              "(no ES run needs more)")


def check_batch(optimizer, dimension: int, where: str = "") -> None:
    """The candidates ``optimizer`` evaluates per iteration on ``dimension`` parameters are at
    most ``POPULATION_CAP``; else a usage error (``where``: the run's source, for the message)."""
    size = optimizer.population_size_for(dimension)
    if size > POPULATION_CAP:
        raise UsageError(f"{optimizer.name} would evaluate {size:,} candidates per iteration on {dimension} "
                         f"parameters{where}; sigmascope runs at most {POPULATION_CAP:,}, more than any ES run needs")


INT_TYPES = {"population_size": population}  # int hyperparameters with a type of their own


@dataclasses.dataclass
class Flag:
    argument: str  # the constructor argument
    flag: str  # e.g. --learning-rate
    kind: str  # float, int, bool or choice
    choices: tuple[str, ...] | None = None
    owners: dict[str, tuple[str, object]] = dataclasses.field(default_factory=dict)  # optimizer: (help, default)

    @property
    def dest(self) -> str:
        return self.flag[2:].replace("-", "_")

    def help(self) -> str:
        """'openai-es, ga: what it means (default 0.1; ga 0.02); cma-es: ...'."""
        meanings: dict[str, list[str]] = {}
        for owner, (text, _) in self.owners.items():
            meanings.setdefault(text, []).append(owner)
        parts = []
        for text, owners in meanings.items():
            defaults = {owner: self.owners[owner][1] for owner in owners}
            parts.append(f"{', '.join(owners)}: {text}{_defaults(defaults, self.kind)}")
        return "; ".join(parts)


def _defaults(defaults: dict[str, object], kind: str) -> str:
    if kind == "bool":
        return ""
    values = [value for value in defaults.values() if value is not None]
    if not values:
        return ""
    common = max(values, key=values.count)
    others = [f"{owner} {value:g}" if isinstance(value, float) else f"{owner} {value}"
              for owner, value in defaults.items() if value is not None and value != common]
    shown = f"{common:g}" if isinstance(common, float) else str(common)
    return f" (default {'; '.join([shown, *others])})"


def _kind(field: dataclasses.Field) -> str:
    # A string under ``from __future__ import annotations``, else the type itself (a plug-in's).
    annotation = str(getattr(field.type, "__name__", field.type)).replace(" ", "")
    if annotation in ("float", "float|None"):
        return "float"
    if annotation in ("int", "int|None"):
        return "int"
    if annotation == "bool":
        return "bool"
    if annotation == "str" and field.metadata.get("choices"):
        return "choice"
    raise TypeError(f"hyperparameter {field.name} of type {field.type} needs a command-line kind")


def flags() -> dict[str, Flag]:
    """Every command-line hyperparameter of the registered optimizers, by constructor argument."""
    from sigmascope.optimizers.base import Optimizer
    from sigmascope.optimizers.registry import OPTIMIZERS

    inherited = {field.name: field for field in dataclasses.fields(Optimizer)}
    found: dict[str, Flag] = {}
    for name in sorted(OPTIMIZERS):
        optimizer = OPTIMIZERS[name]
        for field in dataclasses.fields(optimizer):
            if not optimizer.uses_update_rule and field.name in UPDATE_RULE_FIELDS:
                continue
            meta = field.metadata or inherited[field.name].metadata  # a plain override keeps the base's help
            if not meta.get("command_line"):
                continue
            flag = found.setdefault(field.name, Flag(field.name, meta["flag"] or "--" + field.name.replace("_", "-"),
                                                     _kind(field), meta.get("choices")))
            flag.owners[name] = (meta["help"], field.default)
    return found


def add_flags(parser, declared: dict[str, Flag]) -> None:
    for flag in declared.values():
        if flag.kind == "bool":
            parser.add_argument(flag.flag, action="store_true", default=None, help=flag.help())
        elif flag.kind == "choice":
            parser.add_argument(flag.flag, choices=flag.choices, help=flag.help())
        else:
            kind = number if flag.kind == "float" else INT_TYPES.get(flag.argument, positive_int)
            parser.add_argument(flag.flag, type=kind, help=flag.help())


def chosen(args, optimizer_class, declared: dict[str, Flag]) -> dict:
    """The flags given, as constructor arguments of ``optimizer_class``; flags it does not take
    are a usage error."""
    given = {name: getattr(args, flag.dest) for name, flag in declared.items()}
    given = {name: value for name, value in given.items() if value is not None}
    takes = sorted(flag.flag for flag in declared.values() if optimizer_class.name in flag.owners)
    wrong = [declared[name].flag for name in given if optimizer_class.name not in declared[name].owners]
    if wrong:
        raise UsageError(f"{', '.join(wrong)} does not apply to {optimizer_class.name}; it takes {', '.join(takes)}")
    return given
