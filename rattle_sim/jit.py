"""Optional numba support.

The numerical kernels are written once, in the subset of Python that numba
compiles.  :func:`jitable` marks them so that they run as ordinary
Python/numpy functions when called from Python, and are compiled when called
from a numba-compiled function: on their own, or (``inline=True``) inlined into
the caller before typing, as the pieces of a kernel are.  Without numba the same
functions run unchanged, which is the reference (numpy/scipy) path.

Kernels pass their arrays in bundles, NamedTuples read by field name.  Two
additions to numba keep that free: :func:`njit`'s pipeline passes an inlined
function's arguments on without copying them (``_PassArguments``), and numba's
dead-code elimination keeps every store into an array (``_keep_array_stores``).
The JIT cache is keyed by the sources of :data:`COMPILED_MODULES`.
"""

import collections
import functools
import hashlib
import os
from pathlib import Path
import re
from typing import Union
import warnings

__all__ = ['borrowed', 'COMPILED_MODULES', 'default_cache_dir', 'HAVE_NUMBA', 'Inlined',
           'jitable', 'njit', 'source_fingerprint']

try:  # pragma: no cover - exercised implicitly
    import numba
    from numba.extending import register_jitable as _register_jitable
except ImportError:  # pragma: no cover - numba is a pinned dependency
    numba = None
    _register_jitable = None

#: True when numba is importable and not disabled with RATTLE_SIM_NO_JIT=1.
HAVE_NUMBA = numba is not None and os.environ.get('RATTLE_SIM_NO_JIT', '') != '1'

#: The package's modules that hold compiled code, relative to the package: those that
#: define kernels (``njit``, ``jitable``, numba overloads and intrinsics) and those whose
#: names the kernels read.  A test finds this set in the sources and compares.
COMPILED_MODULES = (
    'jit.py',
    'model/engine.py',
    'model/laws/__init__.py',
    'model/laws/clutch.py',
    'model/laws/mesh.py',
    'model/laws/shaft.py',
    'model/laws/smoothing.py',
    'model/motion.py',
    'solve/dopri.py',
    'solve/events.py',
    'solve/exact.py',
    'solve/modes.py',
    'solve/reference.py',
    'solve/rhs.py',
    'solve/simd.py',
    'solve/trace.py',
)


def source_fingerprint(package: Union[Path, None] = None) -> str:
    """Return a short hash of the compiled modules' sources and the numba version.

    It names the JIT cache's folder: editing a module that holds compiled code (see
    :data:`COMPILED_MODULES`) compiles afresh, editing any other module does not.

    :param package: the package's folder (default: this one)
    """
    digest = hashlib.sha1(str(getattr(numba, '__version__', '')).encode())
    package = Path(__file__).resolve().parent if package is None else Path(package)
    for name in COMPILED_MODULES:
        digest.update(name.encode())
        digest.update((package / name).read_bytes())
    return digest.hexdigest()[:16]


def default_cache_dir() -> Path:
    """Return the per-user JIT cache folder, used when NUMBA_CACHE_DIR is not set.

    ``$XDG_CACHE_HOME/rattle_sim/numba`` (default ``~/.cache/rattle_sim/numba``): a
    ``ros2 run`` from an install tree then never writes into that tree, and only the
    first start after an upgrade compiles.
    """
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return Path(base) / 'rattle_sim' / 'numba'


# numba's on-disk cache checks only the file of each compiled function, not the kernels
# it inlines from other files; a cache directory per source fingerprint keeps it honest.
if HAVE_NUMBA:
    numba.config.CACHE_DIR = os.path.join(numba.config.CACHE_DIR or str(default_cache_dir()),
                                          source_fingerprint())


def jitable(func=None, *, inline: bool = False):
    """Mark ``func`` as callable from compiled code; return it unchanged otherwise.

    :param inline: inline it at numba IR level into its compiled callers (see
        :class:`Inlined`).  Used for hot functions that take arrays, where a call would
        cost reference counting of every array argument, or passing every array's fields
        (a call to a kernel with a dozen arrays copies some hundred words), and for the
        pieces of a kernel
    """
    def mark(f):
        if _register_jitable is None:
            return f
        if inline:
            _quiet_inlined_scope_check(f.__name__)
            return Inlined(f)
        return _register_jitable(inline='never')(f)
    return mark if func is None else mark(func)


#: The parameters of each :class:`Inlined` function, by its qualified name.
_INLINED_PARAMETERS = {}


class Inlined:
    """A function inlined into its compiled callers at numba IR level, before typing.

    numba's untyped inlining pass takes any callable with ``targetoptions['inline']``
    and a ``py_func``, as its own dispatchers have, and the caller then types the
    inlined code with its own, once.  (Typed inlining, of an overload with
    ``inline='always'``, types the callee again at every call site and in every round
    of the caller's type inference: nested pieces of a kernel would compile for
    minutes.)  Called from Python it is the function itself.

    :param func: the function
    """

    #: What numba's inlining pass reads.
    targetoptions = {'inline': 'always'}

    def __init__(self, func) -> None:
        self.py_func = func
        functools.update_wrapper(self, func)
        code = func.__code__
        _INLINED_PARAMETERS.setdefault(func.__qualname__, set()).update(
            code.co_varnames[:code.co_argcount])

    def __call__(self, *args, **kwargs):
        """Call the function (from Python)."""
        return self.py_func(*args, **kwargs)


def _quiet_inlined_scope_check(name: str) -> None:
    """Silence numba's pedantic scope check on the loop variables of an inlined kernel.

    A function inlined at IR level at more than one call site gets its loop variables
    renamed per copy, and numba's SSA pass then warns that ``<name>_v<N>_<variable>``
    is "not in scope" (numba/numba#7802, #8130), at every compile, for code that is
    right: the exact engine's rows are the same bits with and without inlining.  Only
    that warning, for this function's variables, is silenced.
    """
    warnings.filterwarnings('ignore', message=rf"variable '{re.escape(name)}_v\d+_",
                            category=numba.errors.NumbaIRAssumptionWarning)


def njit(func=None, *, fastmath=False):
    """Compile ``func`` with numba (cached on disk), or return it unchanged.

    Its pipeline passes the arguments of the functions inlined into it (:class:`Inlined`)
    on as they are (see :class:`_PassArguments`).

    :param fastmath: numba's fastmath flags, e.g. ``{'contract'}`` to fuse multiply-adds
        (no flag that assumes finite values: kernels test for NaN and inf)
    """
    def compile_(f):
        if not HAVE_NUMBA:
            return f
        return numba.njit(cache=True, fastmath=fastmath, nogil=True,
                          pipeline_class=_Pipeline)(f)
    return compile_ if func is None else compile_(func)


def borrowed(arrays):
    """Return an array (or a tuple of arrays) for use in a kernel without reference counting.

    Compiled, each array is the same (data, shape, strides) without its memory-info
    pointer: numba's reference counting of it (an atomic add at every assignment of
    an array variable and at every call that passes one) then does nothing.  Other
    entries of a tuple pass unchanged.  The kernel may use the result only while
    its caller holds the arrays, and must never return or store it.  From Python it
    is ``arrays`` itself.
    """
    return arrays


if HAVE_NUMBA:  # pragma: no branch - numba is a pinned dependency
    from numba.core import cgutils as _cgutils
    from numba.core import types as _types
    from numba.extending import intrinsic as _intrinsic
    from numba.extending import overload as _overload

    def _unmanage(context, builder, typ, value):
        """Return ``value`` (of numba type ``typ``) with its arrays' meminfo and parent null."""
        if isinstance(typ, _types.Array):
            source = context.make_array(typ)(context, builder, value=value)
            view = context.make_array(typ)(context, builder)
            _cgutils.copy_struct(view, source)
            view.meminfo = _cgutils.get_null_value(view.meminfo.type)
            view.parent = _cgutils.get_null_value(view.parent.type)
            return view._getvalue()
        if isinstance(typ, _types.BaseTuple):
            for i, item in enumerate(typ):
                value = builder.insert_value(
                    value, _unmanage(context, builder, item, builder.extract_value(value, i)),
                    i)
        return value

    @_intrinsic
    def _unmanaged(typingctx, arrays):
        """Type and emit :func:`borrowed`."""
        def codegen(context, builder, signature, args):
            return _unmanage(context, builder, arrays, args[0])

        return arrays(arrays), codegen

    @_overload(borrowed, inline='always')
    def _borrowed_impl(arrays):
        """Compile :func:`borrowed`."""
        return lambda arrays: _unmanaged(arrays)

    from numba.core import datamodel as _datamodel
    from numba.core.imputils import lower_constant as _lower_constant
    from numba.core.typing.typeof import typeof_impl as _typeof_impl

    class _InlinedType(_types.Opaque):
        """The type of an :class:`Inlined` global that its inlining left behind, unused."""

    _INLINED = _InlinedType('inlined function')
    _datamodel.register_default(_InlinedType)(_datamodel.models.OpaqueModel)

    @_typeof_impl.register(Inlined)
    def _typeof_inlined(value, context):
        """Type an inlined function's global (the call itself is inlined before typing)."""
        return _INLINED

    @_lower_constant(_InlinedType)
    def _lower_inlined(context, builder, typ, value):
        """Emit an inlined function's unused global as nothing."""
        return context.get_dummy_value()

    from numba.core import ir as _ir
    from numba.core import ir_utils as _ir_utils

    def _keep_array_stores(instr, args, typemap, func_ir, alias_map, arg_aliases):
        """Count every array (or tuple) variable as the caller's memory, as an argument is.

        numba's dead-code elimination drops a store to an array that it cannot trace
        to an argument or to a variable read later.  It traces an array taken from a
        tuple by index, but not by name (``bundle.x[k] = v``), nor through tuple
        unpacking, nor an array that a tuple built in the function or returned by a
        call holds (numba/numba#7135): the kernels' bundles of arrays, and the pieces
        inlined into a kernel, would lose their stores.  With every array variable an
        argument alias no store into an array is dead to numba (LLVM still removes
        those that are).
        """
        if not isinstance(instr, _ir.Assign):
            return
        lhs = instr.target.name
        kind = None if typemap is None else typemap.get(lhs)
        if kind is None or isinstance(kind, (_types.Array, _types.BaseTuple)):
            arg_aliases.add(lhs)

    _previous = _ir_utils.alias_analysis_extensions.get(_ir.Assign)

    def _alias_assign(instr, *args):
        """Chain :func:`_keep_array_stores` after any extension registered before."""
        if _previous is not None:
            _previous(instr, *args)
        _keep_array_stores(instr, *args)

    _ir_utils.alias_analysis_extensions[_ir.Assign] = _alias_assign


if HAVE_NUMBA:  # pragma: no branch - numba is a pinned dependency
    from numba.core.compiler import Compiler as _Compiler
    from numba.core.compiler import DefaultPassBuilder as _DefaultPassBuilder
    from numba.core.compiler_machinery import FunctionPass as _FunctionPass
    from numba.core.compiler_machinery import register_pass as _register_pass
    from numba.core.untyped_passes import InlineInlinables as _InlineInlinables

    #: The name numba gives a variable of an inlined function: ``<function>_v<id>_<name>``,
    #: the function's own name last where it was inlined in turn (see ``_PassArguments``).
    _BINDING = re.compile(r'^(.*)_v\d+_(\w+)$')

    def _binds_parameter(name: str) -> bool:
        """Return True if variable ``name`` is a parameter of an inlined function."""
        match = _BINDING.match(name)
        if match is None:
            return False
        prefix, variable = match.groups()
        return any(variable in parameters and prefix.endswith(function)
                   for function, parameters in _INLINED_PARAMETERS.items())

    def _copy_scope(scope, memo):
        """Copy a numba IR scope and its maps, not its variables (see ``_InlineOnce``).

        Inlining copies a function's IR block by block, and each block's copy copied the
        function's whole scope, every variable of it again (the cost grew with blocks
        times variables).  The variables of a scope are only read there: the inlined
        ones are renamed copies.
        """
        copied = _ir.Scope.__new__(_ir.Scope)
        memo[id(scope)] = copied
        copied.parent = scope.parent
        copied.loc = scope.loc
        copied.localvars = _ir.VarMap()
        copied.localvars._con = dict(scope.localvars._con)
        copied.redefined = collections.defaultdict(int, scope.redefined)
        copied.var_redefinitions = collections.defaultdict(
            set, {name: set(names) for name, names in scope.var_redefinitions.items()})
        return copied

    @_register_pass(mutates_CFG=False, analysis_only=False)
    class _InlineOnce(_InlineInlinables):
        """numba's inlining of :class:`Inlined` functions, each translated once per kernel.

        numba runs a function's untyped passes again at every call site it inlines; here
        the first result is kept and each call site inlines a copy under a new identity
        (the names of its variables stay unique).  Its copies of a scope share the
        variables (:func:`_copy_scope`).
        """

        _name = 'rattle_sim_inline_once'

        def run_pass(self, state):
            """Inline, with a fresh store of translated functions, copying scopes cheaply."""
            self._translated = {}
            before = getattr(_ir.Scope, '__deepcopy__', None)
            _ir.Scope.__deepcopy__ = _copy_scope
            try:
                return super().run_pass(state)
            finally:
                if before is None:
                    del _ir.Scope.__deepcopy__
                else:
                    _ir.Scope.__deepcopy__ = before

        def _do_work(self, state, work_list, block, i, expr, inline_worker):
            if 'run_untyped_passes' not in vars(inline_worker):
                translate = inline_worker.run_untyped_passes
                store = self._translated

                def run_untyped_passes(func, enable_ssa=False):
                    key = (func, enable_ssa)
                    if key not in store:
                        store[key] = translate(func, enable_ssa)
                    func_ir = store[key].copy()
                    func_ir.func_id = store[key].func_id.derive()
                    return func_ir
                inline_worker.run_untyped_passes = run_untyped_passes
            return super()._do_work(state, work_list, block, i, expr, inline_worker)

    @_register_pass(mutates_CFG=False, analysis_only=False)
    class _PassArguments(_FunctionPass):
        """Use the caller's variable for each argument of an inlined function.

        Inlining binds each parameter to the caller's argument, ``param = arg``: a copy,
        and a reference count of every array it holds (a bundle of fifty arrays costs a
        hundred calls to compile away).  Where the function never assigns the parameter,
        its uses take the argument itself and the copy goes (the caller cannot change its
        variable while the inlined body runs: the body is entered through the binding
        only).
        """

        _name = 'rattle_sim_pass_arguments'

        def __init__(self) -> None:
            _FunctionPass.__init__(self)

        def run_pass(self, state):
            """Replace the bindings of unassigned parameters; return True if any went."""
            func_ir = state.func_ir
            definitions = _ir_utils.build_definitions(func_ir.blocks)
            replace = {}
            for block in func_ir.blocks.values():
                for stmt in block.body:
                    if isinstance(stmt, _ir.Assign) and isinstance(stmt.value, _ir.Var) \
                            and len(definitions.get(stmt.target.name, ())) == 1 \
                            and _binds_parameter(stmt.target.name):
                        replace[stmt.target.name] = stmt.value
            if not replace:
                return False
            for name, var in list(replace.items()):   # a piece passing a parameter on
                while var.name in replace:
                    var = replace[var.name]
                replace[name] = var
            for block in func_ir.blocks.values():
                block.body = [stmt for stmt in block.body
                              if not (isinstance(stmt, _ir.Assign)
                                      and stmt.target.name in replace)]
            _ir_utils.replace_vars(func_ir.blocks, replace)
            func_ir._definitions = _ir_utils.build_definitions(func_ir.blocks)
            return True

    class _Pipeline(_Compiler):
        """numba's nopython pipeline, inlining with ``_InlineOnce``, then ``_PassArguments``."""

        def define_pipelines(self):
            """Return the pipeline."""
            manager = _DefaultPassBuilder.define_nopython_pipeline(self.state)
            manager.passes = [(_InlineOnce if cls is _InlineInlinables else cls, description)
                              for cls, description in manager.passes]
            manager.add_pass_after(_PassArguments, _InlineOnce)
            manager.finalize()
            return [manager]
