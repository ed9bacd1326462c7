"""Typed configurations: one frozen dataclass per configurable thing, each default once.

A configuration is a frozen dataclass whose fields are declared with :func:`option`: a
default, a one-line description for users, and an optional check. From the same dataclass
come the learner's keyword arguments, the command-line flags (:func:`add_arguments`) and
the ROS node parameters (``rvmtd_ros.params``), so a default is written in one place only.

    @dataclass(frozen=True)
    class GPTDConfig:
        nu: float = option(0.1, 'ALD threshold of the dictionary (Eq. 9)', positive)
        ...
        def __post_init__(self):
            validate(self)
"""

from __future__ import annotations

import dataclasses
import math

_DOC = 'doc'
_CHECK = 'check'
_CHOICES = 'choices'


def option(default, doc, check=None, choices=None):
    """A configuration field: ``default``, the description ``doc`` and an optional
    ``check(value)`` that returns ``None`` or what is wrong (e.g. ``'must be > 0'``);
    ``choices``: the values allowed, checked too."""
    if choices is not None and check is None:
        check = one_of(*choices)
    return dataclasses.field(default=default, metadata={_DOC: doc, _CHECK: check,
                                                        _CHOICES: choices})


def fields(cls_or_obj):
    """The configuration's fields: ``(name, default, doc, check, choices)`` in order."""
    out = []
    for f in dataclasses.fields(cls_or_obj):
        out.append((f.name, f.default, f.metadata.get(_DOC, ''), f.metadata.get(_CHECK),
                    f.metadata.get(_CHOICES)))
    return out


def names(cls_or_obj):
    """The configuration's field names, in order."""
    return [f.name for f in dataclasses.fields(cls_or_obj)]


def problems(obj):
    """What is wrong with each field of ``obj``: ``['name: must be > 0 (got -1)', ...]``."""
    out = []
    for name, _, _, check, _ in fields(obj):
        value = getattr(obj, name)
        msg = check(value) if check else None
        if msg:
            out.append(f'{name}: {msg} (got {value!r})')
    return out


def validate(obj):
    """Raise ``ValueError`` naming every field of ``obj`` whose value fails its check."""
    bad = problems(obj)
    if bad:
        raise ValueError(f'{type(obj).__name__}: ' + '; '.join(bad))


def replace(obj, **changes):
    """``dataclasses.replace`` refusing, by name, a field the configuration does not have."""
    names = {f.name for f in dataclasses.fields(obj)}
    unknown = sorted(set(changes) - names)
    if unknown:
        raise ValueError(f'{type(obj).__name__} has no option {", ".join(unknown)}; it has '
                         f'{", ".join(sorted(names))}')
    return dataclasses.replace(obj, **changes)


def as_dict(obj):
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}


def add_arguments(parser, cls, defaults=None, skip=(), prefix=''):
    """Add a ``--flag`` for every field of ``cls`` (``state_var`` -> ``--state-var``) whose
    default is ``None`` on the command line, so that an unset flag keeps the
    configuration's (or ``defaults``') value; see :func:`from_arguments`."""
    base = defaults if defaults is not None else cls()
    for name, _, doc, _, choices in fields(cls):
        if name in skip:
            continue
        default = getattr(base, name)
        flag = '--' + (prefix + name).replace('_', '-')
        kw = {'default': None, 'dest': prefix + name,
              'help': f'{doc} (default {default!r})'.replace('%', '%%')}
        if choices is not None:
            kw['choices'] = choices
        if isinstance(default, bool):
            kw['type'] = _parse_bool
        elif isinstance(default, int):
            kw['type'] = int
        elif isinstance(default, float) or default is None:
            kw['type'] = float
        elif isinstance(default, tuple):
            kw['type'] = float
            kw['nargs'] = '+'
        parser.add_argument(flag, **kw)


def from_arguments(args, cls, defaults=None, prefix=''):
    """The configuration ``defaults`` (or ``cls()``) with the flags the user set."""
    base = defaults if defaults is not None else cls()
    changes = {}
    for name, *_ in fields(cls):
        value = getattr(args, prefix + name, None)
        if value is not None:
            changes[name] = tuple(value) if isinstance(value, list) else value
    return replace(base, **changes)


def _parse_bool(text):
    t = str(text).lower()
    if t in ('1', 'true', 'yes', 'on'):
        return True
    if t in ('0', 'false', 'no', 'off'):
        return False
    raise ValueError(f'not a boolean: {text!r}')


# ---------------------------------------------------------------- checks
def _number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def positive(v):
    return None if _number(v) and v > 0 else 'must be a finite number > 0'


def non_negative(v):
    return None if _number(v) and v >= 0 else 'must be a finite number >= 0'


def unit_interval(v):
    return None if _number(v) and 0 <= v <= 1 else 'must be in [0, 1]'


def open_unit_interval(v):
    return None if _number(v) and 0 < v <= 1 else 'must be in (0, 1]'


def count(v):
    return None if isinstance(v, int) and not isinstance(v, bool) and v >= 1 \
        else 'must be an integer >= 1'


def non_negative_int(v):
    return None if isinstance(v, int) and not isinstance(v, bool) and v >= 0 \
        else 'must be an integer >= 0'


def one_of(*options):
    return lambda v: None if v in options else f'must be one of {", ".join(map(str, options))}'


def optional(check):
    """``check`` for a value that may also be ``None``."""
    return lambda v: None if v is None else check(v)
