/* The binary of Attitude.fmu on Linux (binaries/linux64/Attitude.so): a front
 * for pythonfmu's binary, shipped renamed beside it (Attitude_pythonfmu.so).
 *
 * pythonfmu 0.7.0's binary does not link libpython: it runs only in a process
 * that already has a Python interpreter's symbols. This front
 *  - in a host without libpython (a C program, the Ecos command line) loads the
 *    libpython recorded when the FMU was built (resources/host_python.cfg, or
 *    $ATTITUDE_FMU_LIBPYTHON) into the global namespace, starts the interpreter
 *    with that Python's home and site-packages (numpy) and releases the GIL;
 *    in a Python host (or any host that has libpython) it uses that one;
 *  - then loads pythonfmu's binary and forwards every FMI 2.0 call to it;
 *  - decodes fmuResourceLocation (a file URI, percent-encoded) itself and hands
 *    pythonfmu a plain path, through a symlink in a fresh /tmp directory when the
 *    path has characters pythonfmu mangles ('%', bytes that are not UTF-8);
 *  - refuses fmi2SetString values that are not UTF-8 (pythonfmu would return
 *    fmi2Fatal) with fmi2Error and a logged message, and NULL arrays;
 *  - fails fmi2Instantiate with a logged message, never a crash, when Python or
 *    the resources cannot be found;
 *  - serves the per-step value transport itself (see "Value transport" below):
 *    fmi2SetReal of hot inputs in step mode and fmi2GetReal of the Real outputs
 *    after the slave published them never enter Python.
 * No Python header is needed: the few Python functions used are looked up with
 * dlsym. Build: gcc -shared -fPIC -O2 -o Attitude.so attitude_shim.c -ldl -lpthread
 * (fmu_tools.build_fmu does it).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <limits.h>
#include <pthread.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <wchar.h>

#define EXPORT __attribute__((visibility("default")))

/* ------------------------------------------------------------ FMI 2.0 types */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated }
    fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String,
                                   fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

/* ------------------------------------------------------------ the real binary */
#define REAL_BINARY "Attitude_pythonfmu.so"
#define PYTHON_CFG "host_python.cfg"

#define FMI2_FUNCTIONS(X)                                                                     \
    X(fmi2SetDebugLogging, fmi2Status, (fmi2Component, fmi2Boolean, size_t, const fmi2String *)) \
    X(fmi2Instantiate, fmi2Component,                                                         \
      (fmi2String, fmi2Type, fmi2String, fmi2String, const fmi2CallbackFunctions *,            \
       fmi2Boolean, fmi2Boolean))                                                             \
    X(fmi2FreeInstance, void, (fmi2Component))                                                \
    X(fmi2SetupExperiment, fmi2Status,                                                        \
      (fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real))                 \
    X(fmi2EnterInitializationMode, fmi2Status, (fmi2Component))                               \
    X(fmi2ExitInitializationMode, fmi2Status, (fmi2Component))                                \
    X(fmi2Terminate, fmi2Status, (fmi2Component))                                             \
    X(fmi2Reset, fmi2Status, (fmi2Component))                                                 \
    X(fmi2GetReal, fmi2Status, (fmi2Component, const fmi2ValueReference *, size_t, fmi2Real *)) \
    X(fmi2GetInteger, fmi2Status,                                                             \
      (fmi2Component, const fmi2ValueReference *, size_t, fmi2Integer *))                     \
    X(fmi2GetBoolean, fmi2Status,                                                             \
      (fmi2Component, const fmi2ValueReference *, size_t, fmi2Boolean *))                     \
    X(fmi2GetString, fmi2Status,                                                              \
      (fmi2Component, const fmi2ValueReference *, size_t, fmi2String *))                      \
    X(fmi2SetReal, fmi2Status,                                                                \
      (fmi2Component, const fmi2ValueReference *, size_t, const fmi2Real *))                  \
    X(fmi2SetInteger, fmi2Status,                                                             \
      (fmi2Component, const fmi2ValueReference *, size_t, const fmi2Integer *))               \
    X(fmi2SetBoolean, fmi2Status,                                                             \
      (fmi2Component, const fmi2ValueReference *, size_t, const fmi2Boolean *))               \
    X(fmi2SetString, fmi2Status,                                                              \
      (fmi2Component, const fmi2ValueReference *, size_t, const fmi2String *))                \
    X(fmi2GetFMUstate, fmi2Status, (fmi2Component, fmi2FMUstate *))                           \
    X(fmi2SetFMUstate, fmi2Status, (fmi2Component, fmi2FMUstate))                             \
    X(fmi2FreeFMUstate, fmi2Status, (fmi2Component, fmi2FMUstate *))                          \
    X(fmi2SerializedFMUstateSize, fmi2Status, (fmi2Component, fmi2FMUstate, size_t *))        \
    X(fmi2SerializeFMUstate, fmi2Status, (fmi2Component, fmi2FMUstate, fmi2Byte *, size_t))   \
    X(fmi2DeSerializeFMUstate, fmi2Status,                                                    \
      (fmi2Component, const fmi2Byte *, size_t, fmi2FMUstate *))                              \
    X(fmi2GetDirectionalDerivative, fmi2Status,                                               \
      (fmi2Component, const fmi2ValueReference *, size_t, const fmi2ValueReference *, size_t,  \
       const fmi2Real *, fmi2Real *))                                                         \
    X(fmi2SetRealInputDerivatives, fmi2Status,                                                \
      (fmi2Component, const fmi2ValueReference *, size_t, const fmi2Integer *,                 \
       const fmi2Real *))                                                                     \
    X(fmi2GetRealOutputDerivatives, fmi2Status,                                               \
      (fmi2Component, const fmi2ValueReference *, size_t, const fmi2Integer *, fmi2Real *))    \
    X(fmi2DoStep, fmi2Status, (fmi2Component, fmi2Real, fmi2Real, fmi2Boolean))               \
    X(fmi2CancelStep, fmi2Status, (fmi2Component))                                            \
    X(fmi2GetStatus, fmi2Status, (fmi2Component, const fmi2StatusKind, fmi2Status *))         \
    X(fmi2GetRealStatus, fmi2Status, (fmi2Component, const fmi2StatusKind, fmi2Real *))       \
    X(fmi2GetIntegerStatus, fmi2Status, (fmi2Component, const fmi2StatusKind, fmi2Integer *)) \
    X(fmi2GetBooleanStatus, fmi2Status, (fmi2Component, const fmi2StatusKind, fmi2Boolean *)) \
    X(fmi2GetStringStatus, fmi2Status, (fmi2Component, const fmi2StatusKind, fmi2String *))

static struct {
#define FIELD(name, ret, args) ret(*name) args;
    FMI2_FUNCTIONS(FIELD)
#undef FIELD
} real;

static pthread_mutex_t load_lock = PTHREAD_MUTEX_INITIALIZER;
static int loaded = 0;

/* ------------------------------------------------------------ value transport
 * Each instance owns a Front, shared with its Python slave (fmu/_hardened_slave.py).
 * While pythonfmu's fmi2Instantiate (or fmi2Reset, which builds a new slave) runs,
 * attitude_fmu_front_pending() returns the Front of the instance being made; the
 * slave's __init__ calls it through ctypes, checks magic and size, writes its
 * layout (n_u, y_first, n_y, watch) and keeps u as its input storage. The slave
 * then owns the flags:
 *  - inputs_direct: set while the slave is in step mode (after
 *    fmi2ExitInitializationMode). An fmi2SetReal whose value references all are
 *    hot inputs (0 .. n_u-1) is then stored in u here, without Python; when the
 *    watched slot then holds a number (not NaN), seen is set, which the slave
 *    merges into its own flag before it next needs it.
 *  - outputs_valid: the slave wrote y (the Real outputs y_first .. y_first+n_y-1)
 *    after its current state. An fmi2GetReal of those only is then served from y.
 * The front clears outputs_valid before forwarding any call but the value getters
 * (a getter changes no output in step mode; outside it the slave never sets the
 * flag). Without a slave that attaches (another slave script), both flags stay 0
 * and every call is forwarded. One thread at a time calls an instance (FMI 2.0),
 * and the slave touches its Front only inside forwarded calls: no locking. */
#define FRONT_MAGIC 0x31465441u /* "ATF1" little-endian */
#define FRONT_NU 16
#define FRONT_NY 8
typedef struct {
    unsigned int magic, size;
    int n_u, y_first, n_y, watch; /* the slave's layout (watch < 0: none) */
    int inputs_direct, outputs_valid, seen, spare;
    double u[FRONT_NU];
    double y[FRONT_NY];
    unsigned long long served[2]; /* fmi2SetReal, fmi2GetReal calls served here */
} Front;

static __thread Front *pending_front = NULL;

/* The Front of the instance this thread is instantiating (or resetting), or NULL. */
EXPORT void *attitude_fmu_front_pending(void) { return pending_front; }

/* An instance: pythonfmu's component, its Front and what the front needs to log. */
typedef struct {
    fmi2Component c;
    Front front;
    const fmi2CallbackFunctions *cb;
    char name[256];
    char link_dir[64]; /* temporary directory of the resources symlink, or "" */
} Instance;

/* ------------------------------------------------------------ logging */
static void say(const fmi2CallbackFunctions *cb, const char *name, fmi2Status status,
                const char *fmt, ...) {
    char msg[4096], safe[8192];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    /* the logger takes a printf format: double every '%' of the message */
    size_t j = 0;
    for (size_t i = 0; msg[i] && j + 2 < sizeof safe; i++) {
        safe[j++] = msg[i];
        if (msg[i] == '%') safe[j++] = '%';
    }
    safe[j] = '\0';
    const char *category = status >= fmi2Error ? "logStatusError" : "logStatusWarning";
    if (cb != NULL && cb->logger != NULL)
        cb->logger(cb->componentEnvironment, name ? name : "", status, category, safe);
    else
        fprintf(stderr, "[%s] %s: %s\n", category, name ? name : "Attitude", msg);
}

/* An fmi2Instantiate failure: logged, and written to stderr too (some importers,
 * the Ecos command line among them, show FMU messages only at debug level and
 * then crash on the NULL instance, so the reason must reach the user anyway). */
#define FAIL(cb, name, ...)                                        \
    do {                                                           \
        char fail_msg_[16384];                                     \
        snprintf(fail_msg_, sizeof fail_msg_, __VA_ARGS__);        \
        fprintf(stderr, "Attitude.fmu: %s\n", fail_msg_);          \
        say(cb, name, fmi2Error, "%s", fail_msg_);                 \
    } while (0)

/* ------------------------------------------------------------ helpers */
static int valid_utf8(const unsigned char *s, size_t *bad) {
    size_t i = 0;
    while (s[i]) {
        unsigned char c = s[i];
        size_t n;
        unsigned int cp;
        if (c < 0x80) { i++; continue; }
        else if (c >= 0xC2 && c <= 0xDF) { n = 1; cp = c & 0x1F; }
        else if (c >= 0xE0 && c <= 0xEF) { n = 2; cp = c & 0x0F; }
        else if (c >= 0xF0 && c <= 0xF4) { n = 3; cp = c & 0x07; }
        else { *bad = i; return 0; }
        for (size_t k = 1; k <= n; k++) {
            if ((s[i + k] & 0xC0) != 0x80) { *bad = i; return 0; }
            cp = (cp << 6) | (s[i + k] & 0x3F);
        }
        if ((n == 2 && (cp < 0x800 || (cp >= 0xD800 && cp <= 0xDFFF))) ||
            (n == 3 && (cp < 0x10000 || cp > 0x10FFFF))) {
            *bad = i;
            return 0;
        }
        i += n + 1;
    }
    return 1;
}

static int hexval(char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* The local path of a file URI (file:///p, file://localhost/p, file:/p) or a
 * plain absolute path, percent-decoded into out; 0 when it is neither. */
static int uri_to_path(const char *uri, char *out, size_t size, const char **why) {
    const char *p = uri;
    if (strncmp(p, "file://localhost/", 17) == 0) p += 16;
    else if (strncmp(p, "file:///", 8) == 0) p += 7;
    else if (strncmp(p, "file:/", 6) == 0 && p[6] != '/') p += 5;
    else if (strncmp(p, "file:", 5) == 0) { *why = "a file URI with a host other than localhost"; return 0; }
    else if (p[0] != '/') { *why = "not a file URI (file:///...) nor an absolute path"; return 0; }
    size_t j = 0;
    for (size_t i = 0; p[i]; i++) {
        char c = p[i];
        if (c == '%') {
            int h = hexval(p[i + 1]), l = h < 0 ? -1 : hexval(p[i + 2]);
            if (h < 0 || l < 0) { *why = "a '%' not followed by two hex digits"; return 0; }
            c = (char)(16 * h + l);
            if (c == '\0') { *why = "an encoded NUL byte (%00)"; return 0; }
            i += 2;
        }
        if (j + 1 >= size) { *why = "longer than PATH_MAX"; return 0; }
        out[j++] = c;
    }
    out[j] = '\0';
    while (j > 1 && out[j - 1] == '/') out[--j] = '\0';
    return 1;
}

static int is_dir(const char *p) {
    struct stat st;
    return stat(p, &st) == 0 && S_ISDIR(st.st_mode);
}

static int is_file(const char *p) {
    struct stat st;
    return stat(p, &st) == 0 && S_ISREG(st.st_mode);
}

/* ------------------------------------------------------------ Python */
typedef int (*IntVoid)(void);
typedef void (*VoidInt)(int);
typedef int (*RunString)(const char *);
typedef void *(*SaveThread)(void);
typedef wchar_t *(*DecodeLocale)(const char *, size_t *);
typedef void (*SetHome)(const wchar_t *);

/* key=value lines of resources/host_python.cfg; site may repeat */
typedef struct {
    char libpython[PATH_MAX];
    char home[PATH_MAX];
    char site[8][PATH_MAX];
    int nsite;
} PythonCfg;

static void read_cfg(const char *resources, PythonCfg *cfg) {
    char path[PATH_MAX + 32], line[PATH_MAX + 32];
    memset(cfg, 0, sizeof *cfg);
    snprintf(path, sizeof path, "%s/%s", resources, PYTHON_CFG);
    FILE *f = fopen(path, "r");
    if (f != NULL) {
        while (fgets(line, sizeof line, f)) {
            line[strcspn(line, "\r\n")] = '\0';
            char *eq = strchr(line, '=');
            if (eq == NULL || line[0] == '#') continue;
            *eq = '\0';
            const char *v = eq + 1;
            if (strcmp(line, "libpython") == 0) snprintf(cfg->libpython, PATH_MAX, "%s", v);
            else if (strcmp(line, "home") == 0) snprintf(cfg->home, PATH_MAX, "%s", v);
            else if (strcmp(line, "site") == 0 && cfg->nsite < 8)
                snprintf(cfg->site[cfg->nsite++], PATH_MAX, "%s", v);
        }
        fclose(f);
    }
    const char *env = getenv("ATTITUDE_FMU_LIBPYTHON");
    if (env != NULL && env[0]) {
        snprintf(cfg->libpython, PATH_MAX, "%s", env);
        cfg->home[0] = '\0';  /* that Python's own home and site-packages */
        cfg->nsite = 0;
    }
    env = getenv("ATTITUDE_FMU_PYTHONHOME");
    if (env != NULL && env[0]) snprintf(cfg->home, PATH_MAX, "%s", env);
    env = getenv("ATTITUDE_FMU_PYTHONPATH");
    if (env != NULL && env[0]) {
        char buf[8 * PATH_MAX];
        snprintf(buf, sizeof buf, "%s", env);
        cfg->nsite = 0;
        for (char *tok = strtok(buf, ":"); tok && cfg->nsite < 8; tok = strtok(NULL, ":"))
            snprintf(cfg->site[cfg->nsite++], PATH_MAX, "%s", tok);
    }
}

/* Python code literal of a path (single-quoted, backslashes and quotes escaped) */
static void py_literal(const char *s, char *out, size_t size) {
    size_t j = 0;
    out[j++] = '\'';
    for (size_t i = 0; s[i] && j + 5 < size; i++) {
        unsigned char c = (unsigned char)s[i];
        if (c == '\\' || c == '\'') { out[j++] = '\\'; out[j++] = (char)c; }
        else if (c < 0x20) { j += (size_t)snprintf(out + j, size - j, "\\x%02x", c); }
        else out[j++] = (char)c;
    }
    out[j++] = '\'';
    out[j] = '\0';
}

/* Make sure this process has a running Python; 0 with a message in why. */
static int ensure_python(const char *resources, char *why, size_t size) {
    void *lib = RTLD_DEFAULT;
    PythonCfg cfg;
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized") == NULL) {
        read_cfg(resources, &cfg);
        if (!cfg.libpython[0]) {
            snprintf(why, size, "this host has no Python and the FMU names none (%s/%s is "
                     "missing): set ATTITUDE_FMU_LIBPYTHON to a libpython3.x.so of a Python 3 "
                     "with numpy", resources, PYTHON_CFG);
            return 0;
        }
        lib = dlopen(cfg.libpython, RTLD_NOW | RTLD_GLOBAL);
        if (lib == NULL) {
            const char *err = dlerror();
            snprintf(why, size, "cannot load the Python library %s (%s); the FMU needs the "
                     "Python 3 with numpy it was built with, or ATTITUDE_FMU_LIBPYTHON (and "
                     "ATTITUDE_FMU_PYTHONPATH for its site-packages) naming another one",
                     cfg.libpython, err ? err : "unknown error");
            return 0;
        }
    } else {
        cfg.nsite = 0;
        cfg.home[0] = '\0';
    }
    IntVoid is_init = (IntVoid)dlsym(lib, "Py_IsInitialized");
    if (is_init == NULL) {
        snprintf(why, size, "%s is not a Python library (no Py_IsInitialized)", cfg.libpython);
        return 0;
    }
    if (is_init()) return 1;  /* the host's interpreter (or an earlier instance's) */
    VoidInt init = (VoidInt)dlsym(lib, "Py_InitializeEx");
    RunString run = (RunString)dlsym(lib, "PyRun_SimpleString");
    SaveThread save = (SaveThread)dlsym(lib, "PyEval_SaveThread");
    DecodeLocale decode = (DecodeLocale)dlsym(lib, "Py_DecodeLocale");
    SetHome set_home = (SetHome)dlsym(lib, "Py_SetPythonHome");
    if (!init || !run || !save) {
        snprintf(why, size, "the Python library lacks Py_InitializeEx, PyRun_SimpleString or "
                 "PyEval_SaveThread");
        return 0;
    }
    if (cfg.home[0]) {
        if (!is_dir(cfg.home)) {
            snprintf(why, size, "the Python home %s is not a directory (set "
                     "ATTITUDE_FMU_PYTHONHOME or ATTITUDE_FMU_LIBPYTHON)", cfg.home);
            return 0;
        }
        if (set_home != NULL && decode != NULL) {
            static wchar_t *home = NULL; /* Python keeps the pointer */
            home = decode(cfg.home, NULL);
            if (home != NULL) set_home(home);
        } else {
            setenv("PYTHONHOME", cfg.home, 0);
        }
    }
    init(0); /* no signal handlers: the host owns them */
    char code[16 * PATH_MAX], lit[2 * PATH_MAX + 8];
    size_t n = (size_t)snprintf(code, sizeof code, "import site\n");
    for (int k = 0; k < cfg.nsite; k++) {
        py_literal(cfg.site[k], lit, sizeof lit);
        n += (size_t)snprintf(code + n, sizeof code - n, "site.addsitedir(%s)\n", lit);
    }
    snprintf(code + n, sizeof code - n, "import numpy\n");
    int failed = run(code);
    save(); /* release the GIL: pythonfmu takes it per call, from any thread */
    if (failed) {
        snprintf(why, size, "the Python started from %s cannot import numpy (site-packages: "
                 "%s%s); set ATTITUDE_FMU_PYTHONPATH to the site-packages holding numpy",
                 cfg.libpython, cfg.nsite ? cfg.site[0] : "none recorded",
                 cfg.nsite > 1 ? ", ..." : "");
        return 0;
    }
    return 1;
}

static int load_real(char *why, size_t size) {
    Dl_info info;
    char path[PATH_MAX + 64];
    if (!dladdr((void *)&load_real, &info) || info.dli_fname == NULL) {
        snprintf(why, size, "cannot find the FMU's binary directory (dladdr)");
        return 0;
    }
    snprintf(path, sizeof path, "%s", info.dli_fname);
    char *slash = strrchr(path, '/');
    if (slash != NULL) slash[1] = '\0';
    else path[0] = '\0';
    strncat(path, REAL_BINARY, sizeof path - strlen(path) - 1);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        const char *err = dlerror();
        snprintf(why, size, "cannot load pythonfmu's binary %s (%s)", path,
                 err ? err : "unknown error");
        return 0;
    }
#define LOAD(name, ret, args)                                                         \
    real.name = (ret(*) args)dlsym(lib, #name);                                        \
    if (real.name == NULL) {                                                           \
        snprintf(why, size, "pythonfmu's binary %s has no %s", path, #name);            \
        return 0;                                                                      \
    }
    FMI2_FUNCTIONS(LOAD)
#undef LOAD
    return 1;
}

/* ------------------------------------------------------------ FMI 2.0 */
EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }

EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                                     fmi2String fmuGUID, fmi2String fmuResourceLocation,
                                     const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn) {
    char resources[PATH_MAX], why[2 * PATH_MAX + 512], probe[PATH_MAX + 64];
    const char *name = instanceName ? instanceName : "";
    const char *bad = "";
    if (fmuType != fmi2CoSimulation) {
        FAIL(functions, name, "fmi2Instantiate: Attitude.fmu is a Co-Simulation FMU "
            "only (fmuType = %d requested)", (int)fmuType);
        return NULL;
    }
    if (fmuResourceLocation == NULL ||
        !uri_to_path(fmuResourceLocation, resources, sizeof resources, &bad)) {
        FAIL(functions, name, "fmi2Instantiate: fmuResourceLocation = %s: %s",
            fmuResourceLocation ? fmuResourceLocation : "NULL",
            fmuResourceLocation ? bad : "missing");
        return NULL;
    }
    snprintf(probe, sizeof probe, "%s/slavemodule.txt", resources);
    if (!is_file(probe)) {
        FAIL(functions, name, "fmi2Instantiate: fmuResourceLocation = %s: %s is not "
            "the resources folder of an extracted Attitude.fmu (no slavemodule.txt)",
            fmuResourceLocation, resources);
        return NULL;
    }
    pthread_mutex_lock(&load_lock);
    int ok = loaded || (ensure_python(resources, why, sizeof why) && load_real(why, sizeof why));
    if (ok) loaded = 1;
    pthread_mutex_unlock(&load_lock);
    if (!ok) {
        FAIL(functions, name, "fmi2Instantiate: %s", why);
        return NULL;
    }
    Instance *inst = calloc(1, sizeof *inst);
    if (inst == NULL) {
        FAIL(functions, name, "fmi2Instantiate: out of memory");
        return NULL;
    }
    inst->cb = functions;
    snprintf(inst->name, sizeof inst->name, "%s", name);
    /* pythonfmu turns '%20' into ' ', cuts "file://" anywhere and passes the path to
       Python as UTF-8: a path it would mangle is handed over through a symlink */
    size_t badpos;
    const char *given = resources;
    char link[PATH_MAX];
    if (strchr(resources, '%') || strstr(resources, "file://") ||
        !valid_utf8((const unsigned char *)resources, &badpos)) {
        /* named by the process, so that whoever started it can find what it left */
        snprintf(inst->link_dir, sizeof inst->link_dir, "/tmp/attitude_fmu_link_%ld_XXXXXX",
                 (long)getpid());
        if (mkdtemp(inst->link_dir) == NULL) {
            FAIL(functions, name, "fmi2Instantiate: the resources path %s needs a "
                "symlink in /tmp, which cannot be made (%s)", resources, strerror(errno));
            free(inst);
            return NULL;
        }
        snprintf(link, sizeof link, "%s/resources", inst->link_dir);
        if (symlink(resources, link) != 0) {
            FAIL(functions, name, "fmi2Instantiate: cannot link %s to %s (%s)", link,
                resources, strerror(errno));
            rmdir(inst->link_dir);
            free(inst);
            return NULL;
        }
        given = link;
    }
    inst->front.magic = FRONT_MAGIC;
    inst->front.size = (unsigned int)sizeof(Front);
    inst->front.watch = -1;
    pending_front = &inst->front;
    inst->c = real.fmi2Instantiate(instanceName, fmuType, fmuGUID, given, functions, visible,
                                   loggingOn);
    pending_front = NULL;
    if (inst->c == NULL) {
        if (inst->link_dir[0]) {
            unlink(link);
            rmdir(inst->link_dir);
        }
        free(inst);
        return NULL;
    }
    return inst;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    Instance *inst = c;
    if (inst == NULL) return;
    real.fmi2FreeInstance(inst->c);
    if (inst->link_dir[0]) {
        char link[PATH_MAX];
        snprintf(link, sizeof link, "%s/resources", inst->link_dir);
        unlink(link);
        rmdir(inst->link_dir);
    }
    free(inst);
}

EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                const fmi2String value[]) {
    Instance *inst = c;
    if (inst == NULL) return fmi2Error;
    if (nvr > 0 && (vr == NULL || value == NULL)) {
        say(inst->cb, inst->name, fmi2Error, "fmi2SetString: NULL array of %zu value "
            "references or values; nothing set", nvr);
        return fmi2Error;
    }
    for (size_t i = 0; i < nvr; i++) {
        size_t bad = 0;
        /* (a NULL value goes through: pythonfmu hands the slave None, which it reports) */
        if (value[i] != NULL && !valid_utf8((const unsigned char *)value[i], &bad)) {
            say(inst->cb, inst->name, fmi2Error, "fmi2SetString: the value for valueReference "
                "%u is not UTF-8 (byte 0x%02x at offset %zu); refused, nothing set", vr[i],
                (unsigned char)value[i][bad], bad);
            return fmi2Error;
        }
    }
    inst->front.outputs_valid = 0;
    return real.fmi2SetString(inst->c, vr, nvr, value);
}

/* The per-step calls: served from the instance's Front when the slave allows it. */
EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                              const fmi2Real value[]) {
    Instance *inst = c;
    if (inst == NULL) return fmi2Error;
    Front *f = &inst->front;
    if (f->inputs_direct && (nvr == 0 || (vr != NULL && value != NULL))) {
        const fmi2ValueReference n_u = (fmi2ValueReference)f->n_u;
        size_t i = 0;
        while (i < nvr && vr[i] < n_u) i++;
        if (i == nvr) { /* hot inputs only: stored here, in order (a repeated one: the last) */
            for (i = 0; i < nvr; i++) f->u[vr[i]] = value[i];
            if (f->watch >= 0 && f->u[f->watch] == f->u[f->watch]) f->seen = 1;
            f->served[0]++;
            return fmi2OK;
        }
    }
    f->outputs_valid = 0;
    return real.fmi2SetReal(inst->c, vr, nvr, value);
}

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                              fmi2Real value[]) {
    Instance *inst = c;
    if (inst == NULL) return fmi2Error;
    Front *f = &inst->front;
    if (f->outputs_valid && (nvr == 0 || (vr != NULL && value != NULL))) {
        const fmi2ValueReference first = (fmi2ValueReference)f->y_first;
        const fmi2ValueReference n_y = (fmi2ValueReference)f->n_y;
        size_t i = 0;
        while (i < nvr && vr[i] - first < n_y) i++; /* (unsigned: below first wraps) */
        if (i == nvr) {
            for (i = 0; i < nvr; i++) value[i] = f->y[vr[i] - first];
            f->served[1]++;
            return fmi2OK;
        }
    }
    /* (a getter changes no output in step mode: outputs_valid stands) */
    return real.fmi2GetReal(inst->c, vr, nvr, value);
}

/* How many fmi2SetReal and fmi2GetReal calls of instance c the front served itself
 * (a diagnostic: the tests check that the front is in use). */
EXPORT int attitude_fmu_front_served(fmi2Component c, unsigned long long counts[2]) {
    if (c == NULL || counts == NULL) return -1;
    counts[0] = ((Instance *)c)->front.served[0];
    counts[1] = ((Instance *)c)->front.served[1];
    return 0;
}

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Instance *inst = c;
    if (inst == NULL) return fmi2Error;
    inst->front.outputs_valid = 0; /* the slave publishes y again at the end of the step */
    return real.fmi2DoStep(inst->c, t, h, noSetPrior);
}

EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    Instance *inst = c;
    if (inst == NULL) return fmi2Error;
    Front *f = &inst->front;
    f->inputs_direct = 0;
    f->outputs_valid = 0;
    f->seen = 0;
    /* pythonfmu 0.7.0 answers fmi2Reset with a new slave: it attaches to this Front */
    pending_front = f;
    fmi2Status status = real.fmi2Reset(inst->c);
    pending_front = NULL;
    return status;
}

/* Every other call: unwrap the instance and forward. Any call but a value getter
 * may change the outputs: the slave's published y no longer counts. */
#define C (((Instance *)c)->c)
#define FORWARD(ret, name, params, args)                 \
    EXPORT ret name params {                             \
        if (c == NULL) return fmi2Error;                 \
        ((Instance *)c)->front.outputs_valid = 0;        \
        return real.name args;                           \
    }
#define FORWARD_GETTER(ret, name, params, args)          \
    EXPORT ret name params {                             \
        if (c == NULL) return fmi2Error;                 \
        return real.name args;                           \
    }
FORWARD(fmi2Status, fmi2SetDebugLogging,
        (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]), (C, on, n, cat))
FORWARD(fmi2Status, fmi2SetupExperiment,
        (fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,
         fmi2Boolean stopDefined, fmi2Real stop),
        (C, tolDefined, tol, start, stopDefined, stop))
FORWARD(fmi2Status, fmi2EnterInitializationMode, (fmi2Component c), (C))
FORWARD(fmi2Status, fmi2ExitInitializationMode, (fmi2Component c), (C))
FORWARD(fmi2Status, fmi2Terminate, (fmi2Component c), (C))
FORWARD_GETTER(fmi2Status, fmi2GetInteger,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]),
        (C, vr, n, v))
FORWARD_GETTER(fmi2Status, fmi2GetBoolean,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]),
        (C, vr, n, v))
FORWARD_GETTER(fmi2Status, fmi2GetString,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]),
        (C, vr, n, v))
FORWARD(fmi2Status, fmi2SetInteger,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]),
        (C, vr, n, v))
FORWARD(fmi2Status, fmi2SetBoolean,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]),
        (C, vr, n, v))
FORWARD(fmi2Status, fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (C, s))
FORWARD(fmi2Status, fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (C, s))
FORWARD(fmi2Status, fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (C, s))
FORWARD(fmi2Status, fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *n),
        (C, s, n))
FORWARD(fmi2Status, fmi2SerializeFMUstate,
        (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n), (C, s, b, n))
FORWARD(fmi2Status, fmi2DeSerializeFMUstate,
        (fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s), (C, b, n, s))
FORWARD(fmi2Status, fmi2GetDirectionalDerivative,
        (fmi2Component c, const fmi2ValueReference u[], size_t nu,
         const fmi2ValueReference z[], size_t nz, const fmi2Real du[], fmi2Real dz[]),
        (C, u, nu, z, nz, du, dz))
FORWARD(fmi2Status, fmi2SetRealInputDerivatives,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],
         const fmi2Real v[]),
        (C, vr, n, order, v))
FORWARD(fmi2Status, fmi2GetRealOutputDerivatives,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],
         fmi2Real v[]),
        (C, vr, n, order, v))
FORWARD(fmi2Status, fmi2CancelStep, (fmi2Component c), (C))
FORWARD(fmi2Status, fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v),
        (C, k, v))
FORWARD(fmi2Status, fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v),
        (C, k, v))
FORWARD(fmi2Status, fmi2GetIntegerStatus,
        (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (C, k, v))
FORWARD(fmi2Status, fmi2GetBooleanStatus,
        (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), (C, k, v))
FORWARD(fmi2Status, fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v),
        (C, k, v))
#undef FORWARD_GETTER
#undef FORWARD
#undef C
