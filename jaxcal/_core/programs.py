"""How jaxcal compiles: every program through :func:`program`.

:func:`program` is ``eqx.filter_jit`` with two additions:

- **The compiler options of every jaxcal program** (:data:`COMPILER_OPTIONS`): XLA's CPU
  backend with its loop emitters (``xla_cpu_use_fusion_emitters=False``). On this project's
  programs they compile in 25-35 % less CPU time (``jaxcal calibrate`` of the tracker, empty
  caches: 15.4 -> 10.5 CPU-s; ``jaxcal reproduce``: 336 -> 275) and run nearly as fast (a warm
  ``jaxcal reproduce``: 92.8 against 93.9-97.6 CPU-s, the same tables; the tracker's Jacobian
  program alone, 48 poses: 1.08 -> 1.24 ms; of the tracker's 64 ridge
  parameters at 5-DOF, one at the edge of convergence ended at its iteration limit). It is an option of XLA's CPU backend, measured on
  the CPU only. Its price: a deep chain in which every value is used twice
  (``x = f(x) * g(x[::-1])`` nested 16 times: 1.4 s against 0.06 s) compiles exponentially
  slower than with the fusion emitters. No built-in model's program is shaped so; a user's
  model that is will show it as a long first call.
- **A store of traced programs** (:func:`enable_program_store`): a process that calls a
  program with arguments of the same static configuration and shapes as an earlier process
  loads the program's StableHLO (``jax.export``) from the store instead of tracing and
  lowering the Python code again, which is most of what a warm ``jaxcal calibrate`` spends
  beyond importing JAX (the tracker: 1.7 of 2.4 CPU-s). XLA's persistent compilation cache
  then supplies the compiled executable. Off unless enabled; the ``jaxcal`` command enables it
  beside its compilation cache.

A stored program's key is a SHA-256 of everything its trace depends on: jaxcal's own source
files, the jax and jaxlib versions, the precision mode and backend, the compiler options, the
program's name, the pickled static part of its arguments (every Python value, model and
option that is not an array) and the shapes, dtypes and weak types of the arrays. Whatever is
not jaxcal's or plain data in the static part (a user's model class from a file, a function
such as a visibility test) cannot be keyed on its source, so such calls are not stored: they
trace as ``eqx.filter_jit`` does. Calls made inside a trace (under ``jit``, ``vmap`` or
``grad``) are traced with the caller, as always.
"""

import functools
import hashlib
import io
import os
import pickle
import sys
import tempfile

import equinox as eqx
import jax
import jax.tree_util as jtu
import numpy as np

# Where a call is: at the top level (no trace running), under vmap alone (the compiler options
# apply: the batched program runs at the top level), or inside any other trace, where jax
# refuses compiler options (a nested jit, a linearisation for grad). jax has no public
# spelling of these tests; without its internals every call is treated as one inside a trace:
# no options, no store.
try:
    from jax._src.core import trace_ctx as _trace_context
    from jax._src.core import trace_state_clean as _at_top_level

    def _under_vmap_alone() -> bool:
        trace = _trace_context.trace
        while trace is not None:
            name = type(trace).__name__
            if name == "EvalTrace":
                return True
            if name != "BatchTrace":
                return False
            trace = getattr(trace, "parent_trace", None)
        return False
except ImportError:
    def _at_top_level() -> bool:
        return False

    def _under_vmap_alone() -> bool:
        return False


#: XLA options every jaxcal program is compiled with (see the module docstring for why).
COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}


@functools.lru_cache(maxsize=None)
def compiler_options() -> dict:
    """:data:`COMPILER_OPTIONS` where this jaxlib accepts them (tried once, on a one-line
    program), else none: a jaxlib that drops the option costs compile time, not every program."""
    try:
        jax.jit(lambda x: x + 1, compiler_options=COMPILER_OPTIONS).lower(np.float64(0.0)).compile()
    except Exception:
        return {}
    return dict(COMPILER_OPTIONS)

#: Modules whose objects may appear in a stored program's static arguments: their code is
#: jaxcal's own (part of the key through its source) or fixed by the versions in the key.
_KEYABLE_MODULES = ("jaxcal", "builtins", "numpy", "jax", "jaxlib", "equinox", "collections", "copyreg",
                    "_codecs", "functools")

_store = {"directory": None}


def enable_program_store(directory) -> None:
    """Keep traced jaxcal programs (``jax.export`` StableHLO) in ``directory`` (created private,
    mode 0700), so that a later process loads them instead of tracing them again. Like XLA's
    compilation cache, the directory holds code this process will run: keep it private.
    ``None`` switches the store off."""
    if directory is None:
        _store["directory"] = None
        return
    directory = os.fspath(directory)
    os.makedirs(directory, mode=0o700, exist_ok=True)
    _store["directory"] = directory


def program_store_directory():
    """The directory of :func:`enable_program_store`, or ``None`` when the store is off."""
    return _store["directory"]


@functools.lru_cache(maxsize=None)
def _environment_digest() -> bytes:
    """SHA-256 of jaxcal's source files and the versions a trace depends on."""
    digest = hashlib.sha256()
    root = os.path.dirname(os.path.abspath(__file__))
    for folder, subfolders, files in os.walk(root):
        subfolders[:] = sorted(d for d in subfolders if d != "__pycache__")
        for name in sorted(f for f in files if f.endswith(".py")):
            path = os.path.join(folder, name)
            digest.update(os.path.relpath(path, root).encode())
            with open(path, "rb") as source:
                digest.update(hashlib.sha256(source.read()).digest())
    import jaxlib

    digest.update(repr((jax.__version__, jaxlib.__version__, sys.version_info[:2],
                        sorted(compiler_options().items()))).encode())
    return digest.digest()


class _KeyPickler(pickle.Pickler):
    """A pickler that notes whether every class and function it meets comes from
    :data:`_KEYABLE_MODULES` (a user's model module loaded from a file does not)."""

    def __init__(self, file):
        super().__init__(file, protocol=4)
        self.keyable = True

    def reducer_override(self, obj):
        owner = obj if isinstance(obj, type) or callable(obj) else type(obj)
        module = getattr(owner, "__module__", None) or ""
        if module.split(".")[0] not in _KEYABLE_MODULES:
            self.keyable = False
        return NotImplemented


def _pickled_if_keyable(value):
    """``value`` pickled, or ``None`` where it cannot be keyed (see :class:`_KeyPickler`)."""
    buffer = io.BytesIO()
    pickler = _KeyPickler(buffer)
    try:
        pickler.dump(value)
    except Exception:
        return None
    return buffer.getvalue() if pickler.keyable else None


def _dtype(leaf):
    return np.dtype(leaf.dtype) if hasattr(leaf, "dtype") else np.result_type(leaf)


def _aval(leaf):
    return (tuple(np.shape(leaf)), str(_dtype(leaf)), bool(getattr(leaf, "weak_type", False)))


class _Slot:
    """Where an array of a program's output goes, in the pickled skeleton of the output."""

    def __init__(self, index: int):
        self.index = index


def _output_skeleton(output):
    dynamic, static = eqx.partition(output, eqx.is_array)
    leaves, treedef = jtu.tree_flatten(dynamic)
    slots = jtu.tree_unflatten(treedef, [_Slot(i) for i in range(len(leaves))])
    return leaves, eqx.combine(slots, static, is_leaf=lambda x: isinstance(x, _Slot))


def _fill(skeleton, arrays):
    return jtu.tree_map(lambda x: arrays[x.index] if isinstance(x, _Slot) else x, skeleton,
                        is_leaf=lambda x: isinstance(x, _Slot))


class _Loaded:
    """A program of the store in this process: its call and its output skeleton."""

    def __init__(self, exported, skeleton, name: str):
        def call(*arrays):
            return exported.call(*arrays)

        # The program's own name in JAX's logs (the compile budgets count them by name);
        # through ``jax.jit``, so that ``jax.clear_caches()`` frees its executable.
        call.__name__ = call.__qualname__ = name
        self.call = jax.jit(call, compiler_options=compiler_options())
        self.skeleton = skeleton

    def __call__(self, arrays):
        # Every argument committed to the device: ``jax.jit`` compiles again for an argument
        # that is committed where the first call's was not (the tracker's second stage).
        # Onto the device of those that are (a Monte Carlo block on the second of four host
        # devices), or the default one.
        devices = {d for a in arrays if getattr(a, "committed", False) for d in a.sharding.device_set}
        device = next(iter(devices)) if len(devices) == 1 else jax.local_devices()[0]
        arrays = [a if getattr(a, "committed", False) else jax.device_put(a, device) for a in arrays]
        return _fill(self.skeleton, self.call(*arrays))


class Program:
    """A jaxcal program: ``eqx.filter_jit`` of ``fn`` with :data:`COMPILER_OPTIONS`, stored
    and loaded through the program store when it is enabled (see the module docstring)."""

    def __init__(self, fn):
        functools.update_wrapper(self, fn)
        self._fn = fn
        self._with_options = None  # built at the first call, when the options are known
        self._nested = eqx.filter_jit(fn)  # inside a trace other than vmap's
        self._name = f"{fn.__module__}.{fn.__qualname__}"
        # A lambda or a local function has no name of its own to key a stored program on.
        self._storable = "<" not in fn.__qualname__
        self._loaded = {}

    def __get__(self, instance, owner):
        if instance is None:
            return self
        return functools.partial(self, instance)

    @property
    def _jit(self):
        if self._with_options is None:
            self._with_options = eqx.filter_jit(self._fn, compiler_options=compiler_options())
        return self._with_options

    def lower(self, *args, **kwargs):
        return self._jit.lower(*args, **kwargs)

    def __call__(self, *args, **kwargs):
        if not _at_top_level():
            return self._jit(*args, **kwargs) if _under_vmap_alone() else self._nested(*args, **kwargs)
        directory = _store["directory"]
        if directory is None or not self._storable:
            return self._jit(*args, **kwargs)
        dynamic, static = eqx.partition((args, kwargs), eqx.is_array)
        arrays, treedef = jtu.tree_flatten(dynamic)
        if any(isinstance(a, jax.Array) and len(a.sharding.device_set) > 1 for a in arrays):
            return self._jit(*args, **kwargs)  # stored programs are single-device ones
        try:
            memo = (treedef, static[0], tuple(sorted(static[1].items())), tuple(_aval(a) for a in arrays))
            loaded = self._loaded.get(memo)
        except TypeError:  # an unhashable static value: filter_jit says what it thinks of it
            return self._jit(*args, **kwargs)
        if loaded is None:
            loaded = self._load_or_store(directory, arrays, treedef, static)
            if loaded is False:
                self._loaded[memo] = False
            else:
                self._loaded[memo] = loaded
        if loaded is False:
            return self._jit(*args, **kwargs)
        return loaded(arrays)

    def _key(self, arrays, treedef, static):
        pickled = _pickled_if_keyable((self._name, str(treedef), static))
        if pickled is None:
            return None
        digest = hashlib.sha256(_environment_digest())
        digest.update(pickled)
        digest.update(repr((jax.config.jax_enable_x64, jax.default_backend(),
                            [_aval(a) for a in arrays])).encode())
        return digest.hexdigest()

    def _load_or_store(self, directory, arrays, treedef, static):
        """The stored program for these arguments (stored now if it was not), or ``False``
        where the call cannot be stored."""
        key = self._key(arrays, treedef, static)
        if key is None:
            return False
        path = os.path.join(directory, f"{self._fn.__name__}-{key[:40]}.bin")
        try:
            with open(path, "rb") as file:
                serialized, skeleton = pickle.load(file)
            return _Loaded(jax.export.deserialize(serialized), skeleton, self._fn.__name__)
        except (OSError, EOFError, pickle.UnpicklingError, ValueError, TypeError, AttributeError):
            pass  # not stored yet, or unreadable: trace it again

        holder = {}

        def flat(*flat_arrays):
            args, kwargs = eqx.combine(jtu.tree_unflatten(treedef, flat_arrays), static)
            leaves, holder["skeleton"] = _output_skeleton(self._fn(*args, **kwargs))
            return leaves

        # Named so in JAX's logs: a trace of this program for the store.
        flat.__name__ = flat.__qualname__ = f"stored_{self._fn.__name__}"
        shapes = [jax.ShapeDtypeStruct(np.shape(a), _dtype(a), weak_type=bool(getattr(a, "weak_type", False)))
                  for a in arrays]
        exported = jax.export.export(jax.jit(flat))(*shapes)
        try:
            serialized = exported.serialize()
            content = pickle.dumps((serialized, holder["skeleton"]), protocol=4)
        except Exception:
            return False  # a custom call jax.export cannot serialise, an unpicklable output
        descriptor, temporary = tempfile.mkstemp(dir=directory, prefix=".program-")
        try:
            with os.fdopen(descriptor, "wb") as file:
                file.write(content)
            os.replace(temporary, path)
        except OSError:
            try:
                os.unlink(temporary)
            except OSError:
                pass
        return _Loaded(exported, holder["skeleton"], self._fn.__name__)


def program(fn):
    """Decorator: ``fn`` as a jaxcal :class:`Program` (``eqx.filter_jit`` semantics)."""
    return Program(fn)


__all__ = ["COMPILER_OPTIONS", "Program", "compiler_options", "enable_program_store", "program", "program_store_directory"]
