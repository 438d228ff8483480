/*
 * fmi2_status_shim.c - the FMI 2.0 co-simulation binary of jetcub's FMUs.
 *
 * pythonfmu 0.7's binary cannot return fmi2Error: a Python exception becomes fmi2Fatal (and the
 * instance's Python objects are released, so a later call crashes), a rejected fmi2DoStep can only
 * return fmi2Discard, and fmi2Set* always returns fmi2OK. jetcub's slaves never raise; they log a
 * message with status fmi2Error and leave the instance unchanged (fmus/fmi_layer.py). This shim
 * forwards every FMI 2.0 CS function to pythonfmu's library (loaded from the same directory,
 * INNER_LIBRARY) and returns fmi2Error for every call during which the instance logged an
 * fmi2Error message (FMI 2.0 section 2.1.3: "fmi2Error - the FMU encountered an error"), which is
 * what a master expects of a rejected call. Every other status passes through unchanged; log
 * messages are filtered as described at shim_logger.
 *
 * The Python interpreter. pythonfmu's library does not link libpython: it expects the Python C API
 * in the process and, when no interpreter runs yet, calls Py_Initialize() itself (pythonfmu-export,
 * PyState.hpp), which knows nothing of the environment holding the FMU's requirements and aborts the
 * process when it finds no standard library. So before the first fmi2Instantiate reaches pythonfmu
 * (prepare_python, once per load of this library):
 *   1. no Python C API in the process (a plain C host): dlopen the interpreter library recorded at
 *      build time (JETCUB_LIBPYTHON, else its soname through the loader's search path; environment
 *      variable JETCUB_FMU_LIBPYTHON overrides both) with RTLD_NOW | RTLD_GLOBAL, so that pythonfmu's
 *      library and the extension modules (numpy, ...) resolve against it;
 *   2. no interpreter initialized yet: start one through PyConfig (functions found with dlsym, the
 *      struct layouts from the building interpreter's Python.h) with program_name = the Python
 *      executable recorded at build time (JETCUB_PYTHON_EXECUTABLE; environment variable
 *      JETCUB_FMU_PYTHON overrides it: an executable or an environment directory). Python then
 *      computes its prefix, sys.path and site-packages (a venv's pyvenv.cfg and .pth files
 *      included) as when that executable runs. It installs no signal handlers, leaves the host's C
 *      stdio alone and is never finalized (extension modules cannot be re-initialized in one
 *      process); pythonfmu finds it initialized and uses it (and does not finalize it either);
 *   3. check that the modules the FMU imports (JETCUB_FMU_IMPORTS) are importable.
 * A host that already runs Python (fmpy, libcosimpy in a Python process) keeps its own interpreter:
 * steps 1 and 2 are skipped and the two variables are ignored. A failure in any step makes every
 * fmi2Instantiate log what is missing and how to fix it through the master's logger (fmi2Error,
 * FMI 2.0 section 2.1.5) and return NULL; nothing here exits or crashes the host.
 *
 * Built by fmus/build.py:  cc -shared -fPIC -O2 -I<fmpy/c-code> -I<Python include>
 *                          -include <generated jetcub_fmu_env.h> -DINNER_LIBRARY='"X_pythonfmu.so"'
 *                          fmi2_status_shim.c -o X.so -ldl -lpthread
 * The generated header defines JETCUB_EMBED_PYTHON (Python.h available) and the JETCUB_* strings
 * below; without it the shim only forwards to a Python the host already runs.
 */
#ifdef JETCUB_EMBED_PYTHON
#define PY_SSIZE_T_CLEAN
#include <Python.h> /* first, as the Python C API asks; only types and prototypes are used */
#endif
#ifndef _GNU_SOURCE
#define _GNU_SOURCE
#endif
#include <dlfcn.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "fmi2Functions.h"

#ifndef INNER_LIBRARY
#error "define INNER_LIBRARY, the file name of pythonfmu's library next to this one"
#endif

/* what the build recorded about the interpreter it ran in (all "" when compiled by hand) */
#ifndef JETCUB_FMU_NAME
#define JETCUB_FMU_NAME "this FMU" /* e.g. "JetcubController.fmu" */
#endif
#ifndef JETCUB_LIBPYTHON
#define JETCUB_LIBPYTHON "" /* absolute path of the building interpreter's shared library */
#endif
#ifndef JETCUB_LIBPYTHON_SONAME
#define JETCUB_LIBPYTHON_SONAME "" /* e.g. libpython3.11.so.1.0 */
#endif
#ifndef JETCUB_PYTHON_EXECUTABLE
#define JETCUB_PYTHON_EXECUTABLE "" /* sys.executable of the build (a venv's bin/python) */
#endif
#ifndef JETCUB_PYTHON_PREFIX
#define JETCUB_PYTHON_PREFIX "" /* its sys.prefix */
#endif
#ifndef JETCUB_PYTHON_VERSION
#define JETCUB_PYTHON_VERSION "" /* major.minor, e.g. 3.11 */
#endif
#ifndef JETCUB_FMU_IMPORTS
#define JETCUB_FMU_IMPORTS "" /* comma-separated top-level modules the FMU imports */
#endif
#ifndef JETCUB_NO_EMBEDDING_REASON
#define JETCUB_NO_EMBEDDING_REASON "the shim was compiled without the Python headers"
#endif

#define ENV_PYTHON "JETCUB_FMU_PYTHON"
#define ENV_LIBPYTHON "JETCUB_FMU_LIBPYTHON"
#define MESSAGE_SIZE 4096

/* where the FMU's requirements come from, for the messages below */
#define HOW_TO_DEPLOY                                                                              \
    "the requirements are listed in the FMU's resources/requirements.txt; 'pythonfmu deploy -f " \
    JETCUB_FMU_NAME "' pip-installs them into the environment it runs in"

static struct {
    int ok;                   /* the interpreter runs and has the FMU's modules */
    char error[MESSAGE_SIZE]; /* else: what is wrong and how to fix it */
    char info[MESSAGE_SIZE];  /* which interpreter the FMU runs in (logged when debug logging is on) */
} python;
static pthread_once_t python_once = PTHREAD_ONCE_INIT;

#ifdef JETCUB_EMBED_PYTHON

/* the Python C API, resolved with dlsym (this library does not link libpython); the types come
 * from Python.h, so a call through a pointer is checked like a direct call */
#define PY_FUNCTIONS(X)                                                                            \
    X(Py_IsInitialized) X(Py_GetVersion) X(PyPreConfig_InitPythonConfig) X(Py_PreInitialize)      \
    X(PyConfig_InitPythonConfig) X(PyConfig_SetBytesString) X(PyConfig_Clear)                     \
    X(Py_InitializeFromConfig) X(PyStatus_Exception) X(PyEval_SaveThread) X(PyGILState_Ensure)    \
    X(PyGILState_Release) X(PyDict_New) X(PyDict_GetItemString) X(PyRun_StringFlags)              \
    X(PyUnicode_AsUTF8) X(Py_DecRef) X(PyErr_Clear)

static struct {
#define PY_MEMBER(f) __typeof__(&f) p_##f;
    PY_FUNCTIONS(PY_MEMBER)
#undef PY_MEMBER
} py;

/* every function from `handle` (RTLD_DEFAULT: the process); the first missing one's name, or NULL */
static const char* resolve_python(void* handle)
{
#define PY_RESOLVE(f)                                                                              \
    if (!(py.p_##f = (__typeof__(&f))dlsym(handle, #f))) return #f;
    PY_FUNCTIONS(PY_RESOLVE)
#undef PY_RESOLVE
    return NULL;
}

/* step 1: the interpreter library; 0 on success, else python.error is set */
static int load_libpython(void)
{
    const char* env = getenv(ENV_LIBPYTHON);
    const char* tried[2] = {NULL, NULL};
    char errors[2][1024] = {"", ""};
    void* handle = NULL;
    if (env && *env) {
        tried[0] = env;
    } else {
        tried[0] = *JETCUB_LIBPYTHON ? JETCUB_LIBPYTHON : NULL;
        tried[1] = *JETCUB_LIBPYTHON_SONAME ? JETCUB_LIBPYTHON_SONAME : NULL;
    }
    for (int i = 0; i < 2 && !handle; ++i) {
        if (!tried[i]) continue;
        handle = dlopen(tried[i], RTLD_NOW | RTLD_GLOBAL);
        if (!handle) snprintf(errors[i], sizeof errors[i], "%s", dlerror());
    }
    if (!handle) {
        char attempts[2 * sizeof errors[0] + 8] = "";
        for (int i = 0; i < 2; ++i)
            if (tried[i]) {
                size_t n = strlen(attempts);
                snprintf(attempts + n, sizeof attempts - n, "%s%s", n ? "; " : "", errors[i]);
            }
        if (env && *env)
            snprintf(python.error, sizeof python.error,
                     "%s: cannot load the Python library %s=%s (%s); expected the path of a shared "
                     "libpython%s (e.g. libpython%s.so.1.0); unset %s to use the one recorded at build (%s)",
                     JETCUB_FMU_NAME, ENV_LIBPYTHON, env, attempts, JETCUB_PYTHON_VERSION, JETCUB_PYTHON_VERSION,
                     ENV_LIBPYTHON, *JETCUB_LIBPYTHON ? JETCUB_LIBPYTHON : "none");
        else if (!tried[0] && !tried[1])
            snprintf(python.error, sizeof python.error,
                     "%s: the host process runs no Python, and the FMU was built by a Python without a shared "
                     "library (none recorded); set %s to the path of a shared libpython%s, or run the FMU in a "
                     "Python host (fmpy) that has its requirements",
                     JETCUB_FMU_NAME, ENV_LIBPYTHON, JETCUB_PYTHON_VERSION);
        else
            snprintf(python.error, sizeof python.error,
                     "%s: the host process runs no Python, and the Python library recorded at build cannot be "
                     "loaded (%s); install Python %s with its shared library %s, or set %s to the path of a "
                     "shared libpython%s",
                     JETCUB_FMU_NAME, attempts, JETCUB_PYTHON_VERSION, JETCUB_LIBPYTHON_SONAME, ENV_LIBPYTHON,
                     JETCUB_PYTHON_VERSION);
        return -1;
    }
    const char* missing = resolve_python(handle);
    if (missing) {
        snprintf(python.error, sizeof python.error,
                 "%s: the Python library %s has no symbol %s; expected a shared libpython%s (3.8 or newer)",
                 JETCUB_FMU_NAME, (env && *env) ? env : JETCUB_LIBPYTHON, missing, JETCUB_PYTHON_VERSION);
        return -1;
    }
    return 0; /* the handle stays open: the interpreter lives until the process exits */
}

/* before PyConfig is used: the library must be the Python version whose Python.h the shim was
 * compiled with (the struct layouts) and that the FMU was built with; 0 if it is */
static int check_version(void)
{
    const char* version = py.p_Py_GetVersion(); /* callable before initialization */
    char expected[16];
    int n = snprintf(expected, sizeof expected, "%d.%d.", PY_MAJOR_VERSION, PY_MINOR_VERSION);
    if (strncmp(version, expected, (size_t)n) == 0) return 0;
    Dl_info info;
    const char* lib = dladdr((void*)py.p_Py_GetVersion, &info) && info.dli_fname ? info.dli_fname : "?";
    snprintf(python.error, sizeof python.error,
             "%s: the Python library %s is Python %.20s; the FMU was built with Python %d.%d: expected a "
             "libpython%d.%d (set %s to one)",
             JETCUB_FMU_NAME, lib, version, PY_MAJOR_VERSION, PY_MINOR_VERSION, PY_MAJOR_VERSION, PY_MINOR_VERSION,
             ENV_LIBPYTHON);
    return -1;
}

static int is_executable_file(const char* path)
{
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode) && access(path, X_OK) == 0;
}

/* the Python executable whose environment the FMU uses: JETCUB_FMU_PYTHON or the recorded one */
static int python_executable(char* out, size_t size, const char** source)
{
    const char* env = getenv(ENV_PYTHON);
    const char* path = (env && *env) ? env : JETCUB_PYTHON_EXECUTABLE;
    *source = (env && *env) ? ENV_PYTHON : "recorded at build";
    if (!*path) {
        snprintf(python.error, sizeof python.error,
                 "%s: no Python executable was recorded at build; set %s to the Python executable (or the "
                 "venv directory) of a Python %s environment with the FMU's requirements (%s)",
                 JETCUB_FMU_NAME, ENV_PYTHON, JETCUB_PYTHON_VERSION, HOW_TO_DEPLOY);
        return -1;
    }
    struct stat st;
    if (stat(path, &st) != 0) {
        if (env && *env)
            snprintf(python.error, sizeof python.error,
                     "%s: %s=%s does not exist; expected the Python executable (e.g. <venv>/bin/python) or the "
                     "environment directory of a Python %s environment with the FMU's requirements (%s)",
                     JETCUB_FMU_NAME, ENV_PYTHON, path, JETCUB_PYTHON_VERSION, HOW_TO_DEPLOY);
        else
            snprintf(python.error, sizeof python.error,
                     "%s: the Python environment recorded at build (%s) is gone: %s does not exist; set %s to "
                     "the Python executable (e.g. <venv>/bin/python) or the environment directory of a Python %s "
                     "environment with the FMU's requirements (%s), or rebuild the FMU",
                     JETCUB_FMU_NAME, JETCUB_PYTHON_PREFIX, path, ENV_PYTHON, JETCUB_PYTHON_VERSION, HOW_TO_DEPLOY);
        return -1;
    }
    if (S_ISDIR(st.st_mode)) {
        const char* names[] = {"bin/python" JETCUB_PYTHON_VERSION, "bin/python3", "bin/python"};
        for (size_t i = 0; i < sizeof names / sizeof names[0]; ++i) {
            snprintf(out, size, "%s%s%s", path, path[strlen(path) - 1] == '/' ? "" : "/", names[i]);
            if (is_executable_file(out)) return 0;
        }
        snprintf(python.error, sizeof python.error,
                 "%s: %s (%s) is a directory without bin/python%s, bin/python3 or bin/python; expected a Python "
                 "executable or an environment (venv) directory",
                 JETCUB_FMU_NAME, path, *source, JETCUB_PYTHON_VERSION);
        return -1;
    }
    if (!is_executable_file(path)) {
        snprintf(python.error, sizeof python.error,
                 "%s: the Python executable %s (%s) is not an executable file; expected a Python %s "
                 "executable such as <venv>/bin/python",
                 JETCUB_FMU_NAME, path, *source, JETCUB_PYTHON_VERSION);
        return -1;
    }
    snprintf(out, size, "%s", path);
    return 0;
}

static void status_error(const char* what, PyStatus status, const char* executable, const char* source)
{
    snprintf(python.error, sizeof python.error,
             "%s: starting Python from %s (%s) failed in %s: %s%s%s; expected a Python %s installation or "
             "environment (standard library included) with the FMU's requirements: set %s to its executable",
             JETCUB_FMU_NAME, executable, source, what, status.func ? status.func : "",
             status.func ? ": " : "", status.err_msg ? status.err_msg : "(no message)", JETCUB_PYTHON_VERSION,
             ENV_PYTHON);
}

/* step 2: start the interpreter; 0 on success (GIL released), else python.error is set */
static int start_python(char* executable, size_t size, const char** source)
{
    if (python_executable(executable, size, source) != 0) return -1;
    PyPreConfig preconfig;
    py.p_PyPreConfig_InitPythonConfig(&preconfig);
    preconfig.parse_argv = 0;
    preconfig.coerce_c_locale = 0; /* PEP 538 coercion would set LC_CTYPE in the host's environment */
    PyStatus status = py.p_Py_PreInitialize(&preconfig);
    if (py.p_PyStatus_Exception(status)) {
        status_error("Py_PreInitialize", status, executable, *source);
        return -1;
    }
    PyConfig config;
    py.p_PyConfig_InitPythonConfig(&config);
    config.parse_argv = 0;
    config.install_signal_handlers = 0; /* the host owns SIGINT */
    config.configure_c_stdio = 0;       /* and its stdio */
    status = py.p_PyConfig_SetBytesString(&config, &config.program_name, executable);
    if (!py.p_PyStatus_Exception(status)) status = py.p_Py_InitializeFromConfig(&config);
    py.p_PyConfig_Clear(&config);
    if (py.p_PyStatus_Exception(status)) {
        status_error("Py_InitializeFromConfig", status, executable, *source);
        return -1;
    }
    return 0;
}

/* step 3, with the GIL: "" if every module of JETCUB_FMU_IMPORTS is found, else what is missing; a
 * description of the interpreter in python.info */
static const char CHECK[] =
    "import importlib.util, sys\n"
    "missing = []\n"
    "for name in '" JETCUB_FMU_IMPORTS "'.split(','):\n"
    "    try:\n"
    "        if name and importlib.util.find_spec(name) is None:\n"
    "            missing.append(name)\n"
    "    except Exception as exc:\n"
    "        missing.append(f'{name} ({type(exc).__name__}: {exc})')\n"
    "where = (f'the Python environment {sys.prefix} (interpreter {sys.executable}, Python '\n"
    "         f'{sys.version.split()[0]})')\n"
    "missing = f'{where} has no module ' + ', '.join(missing) if missing else ''\n";

static void check_modules(int started_here, const char* executable, const char* source)
{
    PyGILState_STATE gil = py.p_PyGILState_Ensure();
    PyObject* ns = py.p_PyDict_New();
    PyObject* done = ns ? py.p_PyRun_StringFlags(CHECK, Py_file_input, ns, ns, NULL) : NULL;
    PyObject* missing = done ? py.p_PyDict_GetItemString(ns, "missing") : NULL;
    PyObject* where = done ? py.p_PyDict_GetItemString(ns, "where") : NULL;
    const char* text = missing ? py.p_PyUnicode_AsUTF8(missing) : NULL;
    const char* place = where ? py.p_PyUnicode_AsUTF8(where) : NULL;
    if (!done || !text || !place) {
        /* the check itself failed: leave the verdict to pythonfmu's import of the slave */
        py.p_PyErr_Clear();
        python.ok = 1;
    } else if (*text) {
        if (started_here)
            snprintf(python.error, sizeof python.error,
                     "%s: %s (started from %s, %s); install the missing packages there (%s), or set %s to "
                     "the Python executable (e.g. <venv>/bin/python) or the environment directory of a Python %s "
                     "environment that has them",
                     JETCUB_FMU_NAME, text, executable, source, HOW_TO_DEPLOY, ENV_PYTHON, JETCUB_PYTHON_VERSION);
        else
            snprintf(python.error, sizeof python.error,
                     "%s: %s, the host's interpreter the FMU runs in; install the missing packages there (%s)",
                     JETCUB_FMU_NAME, text, HOW_TO_DEPLOY);
    } else {
        python.ok = 1;
        snprintf(python.info, sizeof python.info, "%s runs in %s%s%s%s", JETCUB_FMU_NAME, place,
                 started_here ? ", started by the FMU from " : ", the host's interpreter",
                 started_here ? executable : "", started_here ? (strcmp(source, ENV_PYTHON) == 0
                                                                     ? " (" ENV_PYTHON ")"
                                                                     : " (recorded at build)")
                                                              : "");
    }
    if (ns) py.p_Py_DecRef(ns);
    if (done) py.p_Py_DecRef(done);
    py.p_PyGILState_Release(gil);
}

static void prepare_python(void)
{
    char executable[4096] = "";
    const char* source = "";
    int started_here = 0;
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized")) {
        if (resolve_python(RTLD_DEFAULT) != NULL) {
            python.ok = 1; /* the host's Python predates the 3.8 API used here: use it as pythonfmu does */
            return;
        }
    } else if (load_libpython() != 0) { /* step 1 */
        return;
    }
    if (!py.p_Py_IsInitialized()) { /* step 2 */
        if (check_version() != 0 || start_python(executable, sizeof executable, &source) != 0) return;
        started_here = 1;
    }
    check_modules(started_here, executable, source); /* step 3 */
    if (started_here) py.p_PyEval_SaveThread(); /* release the GIL: pythonfmu takes it per call */
}

#else /* !JETCUB_EMBED_PYTHON */

static void prepare_python(void)
{
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized")) {
        python.ok = 1; /* the host's Python (the only case this build supports) */
        return;
    }
    snprintf(python.error, sizeof python.error,
             "%s: the host process runs no Python and this FMU cannot start one: %s; run it in a Python host "
             "(fmpy) that has its requirements, preload a libpython (LD_PRELOAD) and set PYTHONPATH, or rebuild "
             "it where Python's headers (Python.h) are installed",
             JETCUB_FMU_NAME, JETCUB_NO_EMBEDDING_REASON);
}

#endif

/* a message for the master's logger: FMI 2.0 section 2.1.5 makes `message` a printf format, so a
 * '%' of a path is doubled */
static void log_plain(const fmi2CallbackFunctions* f, fmi2String instanceName, fmi2Status status,
                      fmi2String category, const char* text)
{
    char escaped[2 * MESSAGE_SIZE];
    size_t j = 0;
    for (size_t i = 0; text[i] && j + 2 < sizeof escaped; ++i) {
        if (text[i] == '%') escaped[j++] = '%';
        escaped[j++] = text[i];
    }
    escaped[j] = '\0';
    if (f && f->logger) f->logger(f->componentEnvironment, instanceName, status, category, escaped);
}

#define MAX_CATEGORIES 16

typedef struct {
    fmi2Component inner;              /* pythonfmu's instance */
    fmi2CallbackFunctions master;     /* the master's callbacks */
    fmi2CallbackFunctions to_inner;   /* ours: logger = shim_logger, componentEnvironment = this */
    volatile int error_logged;        /* an fmi2Error message was logged during the current call */
    int debug_logging;                /* the master's loggingOn / fmi2SetDebugLogging */
    size_t n_categories;              /* the master's categories (0: all) */
    char categories[MAX_CATEGORIES][64];
} Wrapper;

/* pythonfmu's functions */
static struct {
    void* handle;
    char error[MESSAGE_SIZE];
    fmi2InstantiateTYPE* Instantiate;
    fmi2FreeInstanceTYPE* FreeInstance;
    fmi2SetDebugLoggingTYPE* SetDebugLogging;
    fmi2SetupExperimentTYPE* SetupExperiment;
    fmi2EnterInitializationModeTYPE* EnterInitializationMode;
    fmi2ExitInitializationModeTYPE* ExitInitializationMode;
    fmi2TerminateTYPE* Terminate;
    fmi2ResetTYPE* Reset;
    fmi2GetRealTYPE* GetReal;
    fmi2GetIntegerTYPE* GetInteger;
    fmi2GetBooleanTYPE* GetBoolean;
    fmi2GetStringTYPE* GetString;
    fmi2SetRealTYPE* SetReal;
    fmi2SetIntegerTYPE* SetInteger;
    fmi2SetBooleanTYPE* SetBoolean;
    fmi2SetStringTYPE* SetString;
    fmi2GetFMUstateTYPE* GetFMUstate;
    fmi2SetFMUstateTYPE* SetFMUstate;
    fmi2FreeFMUstateTYPE* FreeFMUstate;
    fmi2SerializedFMUstateSizeTYPE* SerializedFMUstateSize;
    fmi2SerializeFMUstateTYPE* SerializeFMUstate;
    fmi2DeSerializeFMUstateTYPE* DeSerializeFMUstate;
    fmi2GetDirectionalDerivativeTYPE* GetDirectionalDerivative;
    fmi2SetRealInputDerivativesTYPE* SetRealInputDerivatives;
    fmi2GetRealOutputDerivativesTYPE* GetRealOutputDerivatives;
    fmi2DoStepTYPE* DoStep;
    fmi2CancelStepTYPE* CancelStep;
    fmi2GetStatusTYPE* GetStatus;
    fmi2GetRealStatusTYPE* GetRealStatus;
    fmi2GetIntegerStatusTYPE* GetIntegerStatus;
    fmi2GetBooleanStatusTYPE* GetBooleanStatus;
    fmi2GetStringStatusTYPE* GetStringStatus;
} inner;

static pthread_once_t load_once = PTHREAD_ONCE_INIT;

#define LOAD(name)                                                                           \
    inner.name = (fmi2##name##TYPE*)dlsym(inner.handle, "fmi2" #name);                      \
    if (!inner.name) {                                                                       \
        snprintf(inner.error, sizeof inner.error, "%.3000s has no symbol fmi2" #name, path); \
        inner.handle = NULL;                                                                 \
        return;                                                                              \
    }

static void load_inner(void)
{
    Dl_info info;
    char path[4096];
    if (!dladdr((void*)&load_inner, &info) || !info.dli_fname) {
        snprintf(inner.error, sizeof inner.error, "fmi2_status_shim: cannot locate its own library");
        return;
    }
    snprintf(path, sizeof path, "%s", info.dli_fname);
    char* slash = strrchr(path, '/');
    size_t dir = slash ? (size_t)(slash - path + 1) : 0;
    snprintf(path + dir, sizeof path - dir, "%s", INNER_LIBRARY);
    inner.handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!inner.handle) {
        snprintf(inner.error, sizeof inner.error, "fmi2_status_shim: %s", dlerror());
        return;
    }
    LOAD(Instantiate) LOAD(FreeInstance) LOAD(SetDebugLogging) LOAD(SetupExperiment)
    LOAD(EnterInitializationMode) LOAD(ExitInitializationMode) LOAD(Terminate) LOAD(Reset)
    LOAD(GetReal) LOAD(GetInteger) LOAD(GetBoolean) LOAD(GetString)
    LOAD(SetReal) LOAD(SetInteger) LOAD(SetBoolean) LOAD(SetString)
    LOAD(GetFMUstate) LOAD(SetFMUstate) LOAD(FreeFMUstate) LOAD(SerializedFMUstateSize)
    LOAD(SerializeFMUstate) LOAD(DeSerializeFMUstate) LOAD(GetDirectionalDerivative)
    LOAD(SetRealInputDerivatives) LOAD(GetRealOutputDerivatives) LOAD(DoStep) LOAD(CancelStep)
    LOAD(GetStatus) LOAD(GetRealStatus) LOAD(GetIntegerStatus) LOAD(GetBooleanStatus) LOAD(GetStringStatus)
}

/* when the master unloads this library, unload pythonfmu's too (as without the shim) */
__attribute__((destructor)) static void unload_inner(void)
{
    if (inner.handle) dlclose(inner.handle);
    inner.handle = NULL;
}

/* pythonfmu 0.7 forwards Python log messages only while debug logging is on, so the inner instance
 * always logs (see fmi2Instantiate / fmi2SetDebugLogging) and the shim filters for the master:
 * warnings and errors always reach it (FMI 2.0 section 2.1.5 makes only debug logging optional),
 * other messages when the master enabled debug logging for their category. pythonfmu passes the
 * Python message as the format, without arguments: it is forwarded as is. */
static void shim_logger(fmi2ComponentEnvironment env, fmi2String instanceName, fmi2Status status,
                        fmi2String category, fmi2String message, ...)
{
    Wrapper* w = (Wrapper*)env;
    if (status == fmi2Error) w->error_logged = 1;
    int wanted = status >= fmi2Warning;
    if (!wanted && w->debug_logging) {
        wanted = w->n_categories == 0;
        for (size_t i = 0; i < w->n_categories && !wanted; ++i)
            wanted = category && strcmp(category, w->categories[i]) == 0;
    }
    if (wanted && w->master.logger)
        w->master.logger(w->master.componentEnvironment, instanceName, status, category, message);
}

static fmi2Status result(Wrapper* w, fmi2Status status)
{
    return (w->error_logged && status < fmi2Error) ? fmi2Error : status;
}

#define W ((Wrapper*)c)
#define FORWARD(name, ...)                                                 \
    if (!c) return fmi2Error;                                              \
    W->error_logged = 0;                                                   \
    return result(W, inner.name(W->inner, __VA_ARGS__))
#define FORWARD0(name)                                                     \
    if (!c) return fmi2Error;                                              \
    W->error_logged = 0;                                                   \
    return result(W, inner.name(W->inner))

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions* functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    if (!functions) return NULL; /* FMI 2.0 section 2.1.5: the callbacks are required */
    /* the interpreter first: pythonfmu's library needs the Python C API to load at all */
    pthread_once(&python_once, prepare_python);
    if (!python.ok) {
        log_plain(functions, instanceName, fmi2Error, "logStatusError", python.error);
        return NULL;
    }
    if (loggingOn == fmi2True && python.info[0]) log_plain(functions, instanceName, fmi2OK, "logAll", python.info);
    pthread_once(&load_once, load_inner);
    if (!inner.handle) {
        log_plain(functions, instanceName, fmi2Fatal, "logStatusFatal", inner.error);
        return NULL;
    }
    Wrapper* w = (Wrapper*)calloc(1, sizeof(Wrapper));
    if (!w) return NULL;
    w->master = *functions;
    w->to_inner = *functions;
    w->to_inner.logger = shim_logger;
    w->to_inner.stepFinished = NULL; /* pythonfmu never steps asynchronously */
    w->to_inner.componentEnvironment = w;
    w->debug_logging = loggingOn == fmi2True;
    w->inner = inner.Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, &w->to_inner, visible,
                                 fmi2True);
    if (!w->inner) {
        free(w);
        return NULL;
    }
    return w;
}

void fmi2FreeInstance(fmi2Component c)
{
    if (!c) return;
    inner.FreeInstance(W->inner);
    free(c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String categories[])
{
    if (!c) return fmi2Error;
    if (n > MAX_CATEGORIES) n = MAX_CATEGORIES;
    W->debug_logging = loggingOn == fmi2True;
    W->n_categories = 0;
    for (size_t i = 0; i < n; ++i)
        if (categories && categories[i]) snprintf(W->categories[W->n_categories++], 64, "%s", categories[i]);
    W->error_logged = 0;
    return result(W, inner.SetDebugLogging(W->inner, fmi2True, 0, NULL)); /* the inner keeps logging all */
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    FORWARD(SetupExperiment, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { FORWARD0(EnterInitializationMode); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { FORWARD0(ExitInitializationMode); }
fmi2Status fmi2Terminate(fmi2Component c) { FORWARD0(Terminate); }
fmi2Status fmi2Reset(fmi2Component c) { FORWARD0(Reset); }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    FORWARD(GetReal, vr, nvr, value);
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    FORWARD(GetInteger, vr, nvr, value);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    FORWARD(GetBoolean, vr, nvr, value);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    FORWARD(GetString, vr, nvr, value);
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    FORWARD(SetReal, vr, nvr, value);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    FORWARD(SetInteger, vr, nvr, value);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    FORWARD(SetBoolean, vr, nvr, value);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    FORWARD(SetString, vr, nvr, value);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* s) { FORWARD(GetFMUstate, s); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { FORWARD(SetFMUstate, s); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* s) { FORWARD(FreeFMUstate, s); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t* size)
{
    FORWARD(SerializedFMUstateSize, s, size);
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[], size_t size)
{
    FORWARD(SerializeFMUstate, s, bytes, size);
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate* s)
{
    FORWARD(DeSerializeFMUstate, bytes, size, s);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference k[], size_t nk, const fmi2Real dk[],
                                        fmi2Real du[])
{
    FORWARD(GetDirectionalDerivative, u, nu, k, nk, dk, du);
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    FORWARD(SetRealInputDerivatives, vr, nvr, order, value);
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    FORWARD(GetRealOutputDerivatives, vr, nvr, order, value);
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    FORWARD(DoStep, t, h, noSetFMUStatePriorToCurrentPoint);
}
fmi2Status fmi2CancelStep(fmi2Component c) { FORWARD0(CancelStep); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status* v) { FORWARD(GetStatus, s, v); }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real* v) { FORWARD(GetRealStatus, s, v); }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer* v)
{
    FORWARD(GetIntegerStatus, s, v);
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean* v)
{
    FORWARD(GetBooleanStatus, s, v);
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String* v)
{
    FORWARD(GetStringStatus, s, v);
}
