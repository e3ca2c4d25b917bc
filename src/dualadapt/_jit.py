"""Compilation helpers shared by every kernel of the package.

Every piece of math in dualadapt (model dynamics, regressors, friction, the fuzzy basis,
reference trajectories, the control law, the integrator) is written **once**, as a plain
NumPy-style function compiled with numba.  The control law and the closed loop are
*templates* (:func:`higher_order`) that call the pluggable kernels by global name;
:func:`instantiate` binds a model's and a trajectory's kernels and compiles the result, so
the kernels are inlined (a call through a function pointer with array arguments costs about
100 ns here, more than the arithmetic of a two-link arm) and the machine code is cached on
disk across processes.  Setting ``NUMBA_DISABLE_JIT=1`` runs the very same source as Python,
and so does a model whose kernels are Python callables.

Kernel signatures (all arrays C-contiguous float64; outputs are written in place):

=============  ==========================================================================
mass           ``mass(q, a, c, D)``: ``D <- D(q)``, shape ``(n, n)``
coriolis       ``coriolis(q, dq, a, c, C)``: ``C <- C(q, dq)``, shape ``(n, n)``
gravity        ``gravity(q, a, c, G)``: ``G <- G(q)``, shape ``(n,)``
regressor      ``regressor(q, dq, dq_r, ddq_r, c, Y, y0)``: ``Y (n, p)`` and ``y0 (n,)`` with
               ``D ddq_r + C(q, dq) dq_r + G = Y a + y0``
forward        (optional) ``forward(q, dq, f, a, c, ddq) -> bool``: ``ddq <- D^-1 (f - C dq - G)``
inverse        (optional) ``inverse(q, dq, ddq, a, c, tau)``: ``tau <- D ddq + C dq + G``
friction       ``friction(dq, f, F)``: ``F <- F(dq)`` from the per-joint parameter rows ``f``
reference      ``reference(t, r, q_d, dq_d, ddq_d)``: desired motion at time ``t``
=============  ==========================================================================

``a`` is a model's parameter vector (the unknowns an adaptive law learns) and ``c`` its known
constants (gravity, structural options).
"""

from __future__ import annotations

import hashlib
import inspect
import os
import types as _pytypes
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path

import numba as nb
from numba.core.compiler_lock import global_compiler_lock
from numba.core.registry import CPUDispatcher

__all__ = [
    "JIT_OPTIONS",
    "kernel",
    "helper",
    "higher_order",
    "instantiate",
    "unbound",
    "bound_template",
    "generated_template",
    "jit_enabled",
    "njit",
]

@contextmanager
def _scalar_codegen():
    """LLVM's loop and SLP vectorisers off while compiling (restored afterwards)."""
    saved = nb.config.LOOP_VECTORIZE, nb.config.SLP_VECTORIZE
    nb.config.LOOP_VECTORIZE = nb.config.SLP_VECTORIZE = False
    try:
        yield
    finally:
        nb.config.LOOP_VECTORIZE, nb.config.SLP_VECTORIZE = saved


def _linear_ir_copy():
    """numba's ``InlineWorker.inline_ir`` with the callee's IR copied in one deep copy, or None
    where numba's source is not the one this was written against.

    numba copies an inlined callee's IR block by block, each with a deep copy of its own, and
    every variable's deep copy takes the whole scope with it: the copy grows with blocks times
    variables (reported to numba as "Spurious deep copies in inlining").  One deep copy of all the
    blocks copies each object once and shares the scope between the blocks, as the original does
    (``docs/performance.md`` has the figures)."""
    import textwrap

    from numba.core import inline_closurecall as icc

    try:
        src = textwrap.dedent(inspect.getsource(icc.InlineWorker.inline_ir))
    except (OSError, TypeError):  # pragma: no cover - no source (a frozen install)
        return None
    old = ("        def copy_ir(the_ir):\n"
           "            kernel_copy = the_ir.copy()\n"
           "            kernel_copy.blocks = {}\n"
           "            for block_label, block in the_ir.blocks.items():\n"
           "                new_block = copy.deepcopy(the_ir.blocks[block_label])\n"
           "                kernel_copy.blocks[block_label] = new_block\n"
           "            return kernel_copy\n")
    new = ("        def copy_ir(the_ir):\n"
           "            kernel_copy = the_ir.copy()\n"
           "            kernel_copy.blocks = copy.deepcopy(the_ir.blocks)\n"
           "            return kernel_copy\n")
    old, new = (textwrap.indent(textwrap.dedent(x), "    ") for x in (old, new))
    if src.count(old) != 1:
        return None
    ns: dict = {}
    exec(compile(src.replace(old, new), icc.__file__, "exec"), dict(icc.__dict__), ns)
    return icc.InlineWorker, ns["inline_ir"]


_IR_COPY = _linear_ir_copy()


@contextmanager
def _package_compilation():
    """What every compilation this package starts runs under: no vectorisers
    (:class:`_ScalarDispatcher`) and the linear IR copy of :func:`_linear_ir_copy`, both
    restored afterwards."""
    with _scalar_codegen():
        if _IR_COPY is None:  # pragma: no cover - another numba
            yield
            return
        cls, linear = _IR_COPY
        saved = cls.__dict__["inline_ir"]
        cls.inline_ir = linear
        try:
            yield
        finally:
            cls.inline_ir = saved


class _ScalarDispatcher(CPUDispatcher):
    """A numba dispatcher that compiles without LLVM's vectorisers.

    Every loop of the package runs over a handful of joints, parameters or fuzzy sets, with the
    count known only at run time; vectorised, each such loop gets run-time alias and trip-count
    checks and a scalar remainder that cost more than the loop (measured: the paper's closed
    loop 41 -> 34 ms).  Scoped to the compilations this package starts (a user's kernel first
    compiled as part of the package's closed loop is compiled so too); numba's settings are
    restored afterwards, for every other compilation of the process."""

    def compile(self, sig):
        # under numba's compiler lock (re-entrant), so that no other thread's compilation runs
        # with, or restores over, these settings
        with global_compiler_lock, _package_compilation():
            return super().compile(sig)


def njit(fn, **options):
    """``numba.njit(fn, **options)`` with a :class:`_ScalarDispatcher` (``fn`` itself when JIT
    is disabled)."""
    if nb.config.DISABLE_JIT:
        return fn
    options = dict(options)
    cache = options.pop("cache", False)
    options.update(nopython=True, boundscheck=None)
    disp = _ScalarDispatcher(py_func=fn, locals={}, targetoptions=options)
    if cache:
        disp.enable_caching()
    return disp


#: Options of every compiled function.  ``_nrt=False``: the hot path allocates nothing (every
#: array is passed in), so numba's reference counting is not needed; with it, the atomic
#: incref/decref pairs on every array view and named-tuple field took over half of the run time.
JIT_OPTIONS = dict(cache=True, nogil=True, _nrt=False)


def kernel(fn):
    """Compile a pluggable kernel (a model's, a trajectory's, a friction law's).

    Compiled lazily (on first use, for the argument types it meets) and cached on disk; LLVM
    inlines them into the closed loop."""
    return njit(fn, **JIT_OPTIONS)


def helper(fn=None, *, inline: bool = False):
    """Compile an internal helper lazily (specialised on first use, cached on disk).

    ``inline=True`` pastes it into its callers before typing (numba's ``inline="always"``):
    for small helpers with many array arguments, where LLVM leaves the call (passing a 2-D
    array costs nine machine words) and the call costs more than the work."""
    if fn is None:
        return lambda f: helper(f, inline=inline)
    return njit(fn, **JIT_OPTIONS, **({"inline": "always"} if inline else {}))


_TEMPLATES: set[int] = set()

#: the mark of a kernel that calls back into Python (a Pinocchio model's callbacks): what binds
#: it keeps the GIL (:func:`instantiate`), and no C function can run it
CALLS_PYTHON = "_dualadapt_calls_python"


def calls_python(functions) -> bool:
    """Whether any of ``functions`` (``None`` entries skipped) carries the :data:`CALLS_PYTHON` mark."""
    return any(getattr(f, CALLS_PYTHON, False) for f in functions if f is not None)


def unbound(name: str):
    """A placeholder for a kernel that :func:`instantiate` binds (calling it is an error)."""

    def placeholder(*args):
        raise RuntimeError(f"kernel {name} is not bound: call this function through instantiate()")

    placeholder.__name__ = name
    return placeholder


def higher_order(fn):
    """Mark a function that calls pluggable kernels by global name (``REGRESSOR``, ``REFERENCE``,
    ``PLANT_MASS``...).  It is a template: :func:`instantiate` binds the kernels and compiles it,
    so the kernels are inlined into one machine-code function (no call through a pointer)."""
    _TEMPLATES.add(id(fn))
    return fn


@lru_cache(maxsize=None)
def _bound_template(template, bound: tuple):
    glb = dict(template.__globals__)
    glb.update(dict(bound))
    fn = _pytypes.FunctionType(template.__code__, glb, template.__name__, template.__defaults__,
                               template.__closure__)
    # a generated template's source (its slice bounds, say) is part of what it is: it goes into
    # the name beside what is bound, and stays its stamp (two chains that bind the same kernels
    # at other offsets must never share a cache entry)
    source = getattr(template, "__generated_source__", None)
    text = "|".join(f"{k}={_stamp(v)}" for k, v in bound) + ("" if source is None else "|" + source)
    digest = hashlib.sha1(text.encode()).hexdigest()[:16]
    fn.__qualname__ = f"{template.__qualname__}__{digest}"
    fn.__module__ = template.__module__
    if source is not None:
        fn.__generated_source__ = source
    fn.__bound__ = bound  # (what it binds holds in the templates it calls too: see instantiate)
    _TEMPLATES.add(id(fn))  # (the cache keeps fn alive, so its id stays its own)
    return fn


def bound_template(template, **bound):
    """A copy of the function ``template`` with the global names ``bound`` bound now (kernels,
    other templates, integer constants), itself a template: :func:`instantiate` binds the rest.

    Its name carries a hash of what it binds, so that two copies never share a cache entry.
    The same arguments give the same copy."""
    return _bound_template(template, tuple(sorted(bound.items())))


def generated_template(source: str, name: str, module_globals: dict, label: str | None = None, **bound):
    """A template compiled from ``source`` (which defines the function ``name``) in the module of
    ``module_globals``, with the names ``bound`` bound: for templates whose shape depends on a
    count (a controller's number of terms), written out flat rather than nested.

    The source is registered with :mod:`linecache` under a file name of its own,
    ``<dualadapt LABEL HASH>``, so a traceback through it (compiled or run as Python) shows its
    real lines; numba files its cache beside the module's (:class:`GeneratedSourceLocator`).  Its
    stamp (the cache key of what binds it) is its source."""
    filename = generated_filename(source, label or name)
    code = compile(source, filename, "exec")
    ns: dict = {}
    exec(code, dict(module_globals), ns)
    fn = ns[name]
    fn.__generated_source__ = source
    return bound_template(fn, **bound)


_GENERATED: dict[str, str] = {}


def generated_filename(source: str, label: str) -> str:
    """The file name under which ``source`` is registered with :mod:`linecache` (made once)."""
    import linecache

    filename = f"<dualadapt {label} {hashlib.sha1(source.encode()).hexdigest()[:10]}>"
    if filename not in _GENERATED:
        _GENERATED[filename] = source
        # (no modification time: linecache.checkcache never drops it)
        linecache.cache[filename] = (len(source), None, source.splitlines(True), filename)
    return filename


def _generated_locator():
    """numba's cache locator for code compiled from :func:`generated_template`'s source: filed in
    the cache folder of the module it runs in, stamped with that module's stamp and its source."""
    from numba.core import caching

    class GeneratedSourceLocator(caching._CacheLocator):
        def __init__(self, inner, source):
            self._inner, self._source = inner, source

        def ensure_cache_path(self):
            self._inner.ensure_cache_path()

        def get_cache_path(self):
            return self._inner.get_cache_path()

        def get_source_stamp(self):
            return (self._inner.get_source_stamp(), hashlib.sha1(self._source.encode()).hexdigest())

        def get_disambiguator(self):
            return self._inner.get_disambiguator()

        @classmethod
        def from_function(cls, py_func, py_file):
            source = _GENERATED.get(py_file)
            home = py_func.__globals__.get("__file__")
            if source is None or home is None:
                return None
            for other in caching.CacheImpl._locator_classes:
                if other is not cls:
                    inner = other.from_function(py_func, home)
                    if inner is not None:
                        return cls(inner, source)
            return None

    if not any(c.__name__ == "GeneratedSourceLocator" for c in caching.CacheImpl._locator_classes):
        caching.CacheImpl._locator_classes.insert(0, GeneratedSourceLocator)
    return GeneratedSourceLocator


GeneratedSourceLocator = _generated_locator()


def _package_locator():
    """numba's cache locator for the package's own compiled functions: numba's own, with the
    package's digest (:func:`package_digest`) in the source stamp.  numba invalidates a cached
    function when its own file changes, not when a helper it calls (and has inlined) changes in
    another file; with this stamp, any edit of the package invalidates every cached function of
    it, as it does the instantiated templates."""
    from numba.core import caching

    root = str(Path(__file__).resolve().parent)

    class PackageSourceLocator(caching._CacheLocator):
        def __init__(self, inner):
            self._inner = inner

        def ensure_cache_path(self):
            self._inner.ensure_cache_path()

        def get_cache_path(self):
            return self._inner.get_cache_path()

        def get_source_stamp(self):
            return (self._inner.get_source_stamp(), package_digest())

        def get_disambiguator(self):
            return self._inner.get_disambiguator()

        @classmethod
        def from_function(cls, py_func, py_file):
            if not str(Path(py_file).resolve()).startswith(root + os.sep):
                return None
            for other in caching.CacheImpl._locator_classes:
                if other.__name__ not in ("PackageSourceLocator", "GeneratedSourceLocator"):
                    inner = other.from_function(py_func, py_file)
                    if inner is not None:
                        return cls(inner)
            return None

    classes = caching.CacheImpl._locator_classes
    if not any(c.__name__ == "PackageSourceLocator" for c in classes):
        at = next((k + 1 for k, c in enumerate(classes) if c.__name__ == "GeneratedSourceLocator"), 0)
        classes.insert(at, PackageSourceLocator)
    return PackageSourceLocator


PackageSourceLocator = _package_locator()


@lru_cache(maxsize=1)
def package_digest() -> str:
    """Hash of every source file of the package.

    numba's on-disk cache of a function does not notice a change in the functions it calls (and
    the closed loop inlines many); mixing this digest into the name of every instantiated
    template makes any edit of the package recompile them rather than load stale machine code.
    """
    from pathlib import Path

    root = Path(__file__).resolve().parent
    h = hashlib.sha1()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def _own_code(obj) -> bool:
    """Whether ``obj`` is a function (plain, compiled or a template) of code outside this package
    and outside the numerical libraries: a user's, whose source the package's digest does not
    cover."""
    f = getattr(obj, "py_func", obj)
    if not isinstance(f, _pytypes.FunctionType):
        return False
    module = (getattr(f, "__module__", None) or "").split(".")[0]
    return module not in ("dualadapt", "numpy", "numba", "scipy", "math", "builtins")


def _reached(fn, seen: set) -> list:
    """The user functions ``fn`` calls by global name, recursively (see :func:`_own_code`)."""
    f = getattr(fn, "py_func", fn)
    code = getattr(f, "__code__", None)
    if code is None:
        return []
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, _pytypes.CodeType):
            names |= set(const.co_names)
    out = []
    for name in sorted(names):
        obj = f.__globals__.get(name)
        if obj is not None and id(obj) not in seen and _own_code(obj):
            seen.add(id(obj))
            out.append(obj)
            out += _reached(obj, seen)
    return out


def _stamp(obj) -> str:
    """What a bound function is, for a cache key: its name and source, and the source of every
    user function it calls (a change in a plugin's helper recompiles, and re-checks, what calls
    it)."""
    text = _own_stamp(obj)
    if _own_code(obj):
        text += "".join("|" + _own_stamp(g) for g in _reached(obj, {id(obj)}))
    return text


def _own_stamp(obj) -> str:
    src = getattr(obj, "py_func", obj)
    text = getattr(src, "__generated_source__", None)  # (a function made by generated_template)
    if isinstance(src, type):
        # a class bound into a template (the named tuple of a kernel's views): its name says what
        # it is (dualadapt.views), and inspect would parse its module's whole source for it
        text = f"class {src.__module__}.{src.__qualname__}{getattr(src, '_fields', '')}"
    elif text is None:
        try:
            text = inspect.getsource(src)
        except (OSError, TypeError):
            text = repr(src)
    return f"{getattr(src, '__module__', '')}.{getattr(src, '__qualname__', repr(src))}:{text}"


@lru_cache(maxsize=None)
def instantiate(template, bindings: tuple, compiled: bool):
    """``template`` with the kernels of ``bindings`` (``((name, fn), ...)``) bound.

    Higher-order callees of the template are instantiated with the same bindings.  What a
    :func:`bound_template` binds itself holds over ``bindings`` in it and in the templates it calls
    (so that one function can hold several controllers' laws, each with its own kernels).  With
    ``compiled`` the result is numba-compiled and cached on disk under a name that hashes the
    bound kernels' source and the package's (:func:`package_digest`), so a changed kernel or
    helper never reuses a stale cache entry; otherwise it is
    the same source run by Python (used for models whose kernels are Python callables).
    """
    own = getattr(template, "__bound__", ())
    inner = tuple({**dict(bindings), **dict(own)}.items()) if own else bindings
    glb = dict(template.__globals__)
    glb.update(dict(inner))
    for name in template.__code__.co_names:
        obj = glb.get(name)  # a template of the module, or one bound by name
        if obj is not None and id(obj) in _TEMPLATES:
            glb[name] = instantiate(obj, inner, compiled)
    fn = _pytypes.FunctionType(template.__code__, glb, template.__name__, template.__defaults__,
                               template.__closure__)
    if not compiled:
        return fn
    text = package_digest() + "|" + "|".join(f"{k}={_stamp(v)}" for k, v in bindings)
    digest = hashlib.sha1(text.encode()).hexdigest()[:16]
    fn.__qualname__ = f"{template.__qualname__}__{digest}"
    opts = dict(JIT_OPTIONS)
    if calls_python(v for _, v in bindings):
        # kernels that call back into Python (a Pinocchio model's): the loop keeps the GIL,
        # which every callback needs anyway
        opts["nogil"] = False
    if template.__name__ not in ("simulate_loop", "sampled_loop"):
        opts["inline"] = "always"
    return njit(fn, **opts)


def jit_enabled() -> bool:
    """False when numba runs everything as Python (``NUMBA_DISABLE_JIT=1``)."""
    return not nb.config.DISABLE_JIT
