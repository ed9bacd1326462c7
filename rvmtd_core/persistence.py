"""Saving and loading learners: one ``.npz`` of arrays plus a JSON header, no pickle.

The header holds the learner's class and configuration (its kernel's and the fields of its
:class:`~rvmtd_core.rvmtd.RVMTDConfig` or :class:`~rvmtd_core.gptd.GPTDConfig`). Format
version 2 has them so; version 1 files (RVMTD's method as ``variant``, a ``bootstrap``
option, the statistics' scalars in one positional array) are read and converted.

Files are written atomically (a temporary file in the same folder, flushed, fsynced and
renamed over the target), so a crash mid-save leaves the previous model intact.
"""

from __future__ import annotations

import json
import os
import secrets
import stat
import zipfile

import numpy as np
from rvmtd_core.gptd import GPTD
from rvmtd_core.kernels import StateActionKernel
from rvmtd_core.rvmtd import RVMTD

FORMAT = 'rvmtd-model'
FORMAT_VERSION = 2
READS = (1, 2)
_CLASSES = {'RVMTD': RVMTD, 'GPTD': GPTD}


def _rvmtd_options_v1(config):
    """RVMTD's options as version-1 files hold them, as :class:`RVMTDConfig` fields: the
    method was ``variant`` (``'rvmtd-paper'`` is ``targets='paper'``), and ``bootstrap``
    was always ``'max'``, as it now is."""
    config = dict(config)
    variant = config.pop('variant', 'rvmtd')
    bootstrap = config.pop('bootstrap', 'max')
    if bootstrap != 'max':
        raise ValueError(f"bootstrap {bootstrap!r}: this version bootstraps from the maximum "
                         f"over actions only ('max')")
    if variant == 'rvmtd-paper':
        config['targets'] = 'paper'
    elif variant != 'rvmtd':
        raise ValueError(f'unknown RVMTD variant {variant!r}')
    return config


def _arrays_v1(learner, arrays):
    """A version-1 file's arrays as version 2 names them."""
    arrays = dict(arrays)
    scalars = np.asarray(arrays.pop('scalars'), dtype=float).reshape(-1)
    if isinstance(learner, GPTD):
        arrays['episodes'] = scalars[:1]
        return arrays
    yy, n, ysum, episodes = scalars[:4]
    arrays['episodes'] = np.array([episodes])
    # files from before prior_mean have no offset and no 'e': a zero prior mean
    arrays['offset'] = np.array([scalars[4] if scalars.size > 4 else 0.0])
    C, d, G, b, y = (arrays.pop(k) for k in ('C', 'd', 'G', 'b', 'y'))
    e = arrays.pop('e', np.zeros(np.asarray(d).size))
    if learner.config.targets == 'paper':
        arrays['paper_y'] = y
    else:
        arrays.update(rows_C=C, rows_d=d, rows_G=G, rows_b=b, rows_e=e,
                      rows_moments=np.array([yy, n, ysum]))
    return arrays


def atomic_write_bytes(path, write):
    """Call ``write(fileobj)`` on a temporary file, then rename it onto ``path``.

    The file gets the mode a plain ``open(path, 'wb')`` would give it: that of the file it
    replaces, or for a new file ``0o666`` less the umask (the kernel applies it, so the
    process umask is never changed).
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    prefix = os.path.join(folder, '.' + os.path.basename(path) + '.')
    while True:
        tmp = prefix + secrets.token_hex(4)
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            break
        except FileExistsError:
            continue
    try:
        try:
            os.chmod(fd, stat.S_IMODE(os.stat(path).st_mode))
        except FileNotFoundError:
            pass
        with os.fdopen(fd, 'wb') as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def model_snapshot(learner, extra=None):
    """A copy of everything :func:`save_model` writes, taken now: the learner may change
    afterwards (an episode in progress) and the snapshot stays as it was."""
    header = {
        'format': FORMAT, 'version': FORMAT_VERSION, 'class': type(learner).__name__,
        'config': learner.get_config(), 'extra': extra or {},
    }
    arrays = {k: np.array(v, copy=True) for k, v in learner.get_arrays().items()}
    arrays['__header__'] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    return arrays


def save_snapshot(path, snapshot):
    """Write a :func:`model_snapshot` to ``path`` atomically."""
    atomic_write_bytes(path, lambda f: np.savez(f, **snapshot))


def save_model(path, learner, extra=None):
    """Save ``learner`` (and an optional JSON-able ``extra`` dict) to ``path``.

    :param extra: caller state to keep with the model, e.g. the exploration schedule and
        the RNG state; returned by :func:`load_model`.
    """
    save_snapshot(path, model_snapshot(learner, extra))


def load_model(path):
    """Load a model saved by :func:`save_model`.

    :return: ``(learner, extra)``.
    :raises FileNotFoundError: if ``path`` does not exist.
    :raises ValueError: if the file is truncated, not a model, or of another version.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f'model file {path!r} does not exist')
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise ValueError(f'model file {path!r} is truncated or not a model file: {exc}') from exc
    if '__header__' not in arrays:
        raise ValueError(f'model file {path!r} has no header: not a model saved by rvmtd')
    try:
        header = json.loads(arrays.pop('__header__').tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f'model file {path!r} has a corrupt header: {exc}') from exc
    if header.get('format') != FORMAT:
        raise ValueError(f'model file {path!r} is not an rvmtd model (format '
                         f'{header.get("format")!r})')
    version = header.get('version')
    if version not in READS:
        raise ValueError(f'model file {path!r} has format version {version!r}; this version '
                         f'reads {", ".join(map(str, READS))}')
    cls = _CLASSES.get(header.get('class'))
    if cls is None:
        raise ValueError(f'model file {path!r} holds an unknown learner {header.get("class")!r}')
    config = dict(header['config'])
    kernel = StateActionKernel.from_config(config.pop('kernel'))
    try:
        if version == 1 and cls is RVMTD:
            config = _rvmtd_options_v1(config)
        learner = cls(kernel, **config)
        if version == 1:
            arrays = _arrays_v1(learner, arrays)
        learner.set_arrays(arrays)
    except KeyError as exc:
        raise ValueError(f'model file {path!r} lacks the array {exc.args[0]!r}') from exc
    except ValueError as exc:
        raise ValueError(f'model file {path!r}: {exc}') from exc
    return learner, header.get('extra', {})
