"""Code generation: CasADi functions and NLP solvers as compiled C, cached on disk.

The layers, bottom up: :mod:`.units` (a generated source split into translation units, the
-O level of each, the build records), :mod:`.cache` (the cache folder, whole-file writes,
verification against sidecars, stale temporaries), :mod:`.gcc` (one library built and
installed), :mod:`.background` (the optimised build of a very large source in a detached
process) and :mod:`.build` (compile, load, fall back to CasADi's virtual machine).
"""

from mpc.codegen.build import (
    BACKGROUND_MIN_BYTES,
    MAX_SOURCE_BYTES,
    compile_shared_object,
    compiled_function,
    compiled_nlpsol,
    compiler_available,
    load_compiled,
    nlp_source,
)
from mpc.codegen.cache import (
    CacheUnwritableError,
    cache_dir,
    clean_stale_temporaries,
    discard_library,
    sidecar_path,
    verify_library,
)
from mpc.codegen.gcc import CFLAGS, build_logger
from mpc.codegen.units import (
    BuildEvent,
    generated_units,
    jacobian_like,
    optimisation_flag,
)

__all__ = ["BACKGROUND_MIN_BYTES", "CFLAGS", "MAX_SOURCE_BYTES", "BuildEvent", "CacheUnwritableError",
           "build_logger", "cache_dir", "clean_stale_temporaries", "compile_shared_object", "compiled_function",
           "compiled_nlpsol", "compiler_available", "discard_library", "generated_units", "jacobian_like",
           "load_compiled", "nlp_source", "optimisation_flag", "sidecar_path", "verify_library"]
