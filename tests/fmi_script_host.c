/* A C host that runs a script of FMI 2.0 calls on an FMU binary (tests/test_fmu_transport.py).
 *
 * Usage: fmi_script_host BINARY RESOURCE_URI GUID < script > results
 * Each script line is "<instance 0..7> <command> <args>"; each prints one result
 * line "<status> <values...>" (reals as %.17g, NaN as nan). Commands:
 *   inst                      fmi2Instantiate (status 0, or 9 when NULL)
 *   setup T0 | enter | exit | term | reset | free
 *   set N vr.. v..            fmi2SetReal           get N vr..     fmi2GetReal
 *   geti N vr..               fmi2GetInteger        step T H       fmi2DoStep
 *   sget K | sset K | sfree K fmi2Get/Set/FreeFMUstate, slot K
 *   ser K                     serialize slot K into buffer K
 *   deser K L                 deserialize buffer K into slot L
 *   served                    the C front's counts of fmi2SetReal, fmi2GetReal calls it
 *                             served itself (attitude_fmu_front_served; -1 without it)
 * Messages of the logger callback go to stderr.
 */
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

typedef void *fmi2Component;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef struct {
    void (*logger)(void *, const char *, int, const char *, const char *, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, int);
    void *componentEnvironment;
} Callbacks;

static void logger(void *env, const char *name, int status, const char *category,
                   const char *message, ...) {
    va_list ap;
    (void)env;
    va_start(ap, message);
    fprintf(stderr, "[%s %d %s] ", name, status, category);
    vfprintf(stderr, message, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}

static void *lib;
static void *sym(const char *name) {
    void *p = dlsym(lib, name);
    if (p == NULL) {
        fprintf(stderr, "missing symbol %s\n", name);
        exit(2);
    }
    return p;
}

static void put_real(double v) {
    if (isnan(v)) printf(" nan");
    else printf(" %.17g", v);
}

int main(int argc, char **argv) {
    if (argc != 4) {
        fprintf(stderr, "usage: %s BINARY RESOURCE_URI GUID < script\n", argv[0]);
        return 2;
    }
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "dlopen: %s\n", dlerror());
        return 2;
    }
    fmi2Component (*instantiate)(const char *, int, const char *, const char *, const Callbacks *,
                                 int, int) = sym("fmi2Instantiate");
    int (*setup)(fmi2Component, int, double, double, int, double) = sym("fmi2SetupExperiment");
    int (*enter)(fmi2Component) = sym("fmi2EnterInitializationMode");
    int (*exit_)(fmi2Component) = sym("fmi2ExitInitializationMode");
    int (*term)(fmi2Component) = sym("fmi2Terminate");
    int (*reset)(fmi2Component) = sym("fmi2Reset");
    void (*free_instance)(fmi2Component) = sym("fmi2FreeInstance");
    int (*set_real)(fmi2Component, const fmi2ValueReference *, size_t, const double *) =
        sym("fmi2SetReal");
    int (*get_real)(fmi2Component, const fmi2ValueReference *, size_t, double *) =
        sym("fmi2GetReal");
    int (*get_integer)(fmi2Component, const fmi2ValueReference *, size_t, int *) =
        sym("fmi2GetInteger");
    int (*do_step)(fmi2Component, double, double, int) = sym("fmi2DoStep");
    int (*get_state)(fmi2Component, fmi2FMUstate *) = sym("fmi2GetFMUstate");
    int (*set_state)(fmi2Component, fmi2FMUstate) = sym("fmi2SetFMUstate");
    int (*free_state)(fmi2Component, fmi2FMUstate *) = sym("fmi2FreeFMUstate");
    int (*state_size)(fmi2Component, fmi2FMUstate, size_t *) = sym("fmi2SerializedFMUstateSize");
    int (*serialize)(fmi2Component, fmi2FMUstate, char *, size_t) = sym("fmi2SerializeFMUstate");
    int (*deserialize)(fmi2Component, const char *, size_t, fmi2FMUstate *) =
        sym("fmi2DeSerializeFMUstate");

    int (*served)(fmi2Component, unsigned long long *) = dlsym(lib, "attitude_fmu_front_served");
    Callbacks cb = {logger, calloc, free, NULL, NULL};
    fmi2Component inst[8] = {0};
    fmi2FMUstate slot[8] = {0};
    char *buf[8] = {0};
    size_t buf_size[8] = {0};
    char line[65536];
    while (fgets(line, sizeof line, stdin)) {
        int id, n = 0, status = 0, k, l;
        char cmd[16];
        if (sscanf(line, "%d %15s %n", &id, cmd, &n) < 2 || id < 0 || id >= 8) continue;
        char *p = line + n;
        fmi2Component c = inst[id];
        fmi2ValueReference vr[64];
        double v[64];
        int iv[64];
        size_t count = 0;
        if (!strcmp(cmd, "set") || !strcmp(cmd, "get") || !strcmp(cmd, "geti")) {
            count = strtoul(p, &p, 10);
            if (count > 64) return 3;
            for (size_t i = 0; i < count; i++) vr[i] = (fmi2ValueReference)strtoul(p, &p, 10);
        }
        if (!strcmp(cmd, "inst")) {
            inst[id] = instantiate("att", 1, argv[3], argv[2], &cb, 0, 0);
            status = inst[id] == NULL ? 9 : 0;
        } else if (!strcmp(cmd, "setup")) status = setup(c, 0, 0.0, strtod(p, NULL), 0, 0.0);
        else if (!strcmp(cmd, "enter")) status = enter(c);
        else if (!strcmp(cmd, "exit")) status = exit_(c);
        else if (!strcmp(cmd, "term")) status = term(c);
        else if (!strcmp(cmd, "reset")) status = reset(c);
        else if (!strcmp(cmd, "free")) { free_instance(c); inst[id] = NULL; }
        else if (!strcmp(cmd, "set")) {
            for (size_t i = 0; i < count; i++) v[i] = strtod(p, &p);
            status = set_real(c, vr, count, v);
        } else if (!strcmp(cmd, "get")) status = get_real(c, vr, count, v);
        else if (!strcmp(cmd, "geti")) status = get_integer(c, vr, count, iv);
        else if (!strcmp(cmd, "step")) {
            double t = strtod(p, &p), h = strtod(p, &p);
            status = do_step(c, t, h, 1);
        } else if (!strcmp(cmd, "sget") && sscanf(p, "%d", &k) == 1) status = get_state(c, &slot[k]);
        else if (!strcmp(cmd, "sset") && sscanf(p, "%d", &k) == 1) status = set_state(c, slot[k]);
        else if (!strcmp(cmd, "sfree") && sscanf(p, "%d", &k) == 1) status = free_state(c, &slot[k]);
        else if (!strcmp(cmd, "ser") && sscanf(p, "%d", &k) == 1) {
            status = state_size(c, slot[k], &buf_size[k]);
            free(buf[k]);
            buf[k] = malloc(buf_size[k] + 1);
            status |= serialize(c, slot[k], buf[k], buf_size[k]);
        } else if (!strcmp(cmd, "deser") && sscanf(p, "%d %d", &k, &l) == 2)
            status = deserialize(c, buf[k], buf_size[k], &slot[l]);
        else if (!strcmp(cmd, "served")) {
            unsigned long long counts[2] = {0, 0};
            status = served == NULL ? -1 : served(c, counts);
            if (status == 0) printf("0 %llu %llu\n", counts[0], counts[1]);
            else printf("-1\n");
            fflush(stdout);
            continue;
        } else {
            fprintf(stderr, "unknown command: %s", line);
            return 3;
        }
        printf("%d", status);
        if (!strcmp(cmd, "get"))
            for (size_t i = 0; i < count; i++) put_real(v[i]);
        if (!strcmp(cmd, "geti"))
            for (size_t i = 0; i < count; i++) printf(" %d", iv[i]);
        printf("\n");
        fflush(stdout);
    }
    /* _exit: pythonfmu 0.7.0's exit-time finalizers can abort a process that ran Python */
    _exit(0);
}
