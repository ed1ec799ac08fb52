/*
 * fmi2_host.c - a minimal FMI 2.0 Co-Simulation host in C99 (dlopen/dlsym only, no FMI library).
 *
 * It runs a system of unzipped FMUs with the Jacobi scheme on libcosim's integer-nanosecond
 * clock, exactly as `python -m cosim run --algorithm jacobi --clock libcosim` does
 * (cosim/engine/master.py), and writes the same result.csv: column `time`, then every output of every
 * instance.  It is the "non-Python FMI tool" of tests/test_c_host.py.
 *
 *     fmi2_host [--libpython PATH] CONFIG OUT.csv
 *
 * --libpython PATH: dlopen(PATH, RTLD_NOW | RTLD_GLOBAL) before any FMU binary, which is what a
 * pythonfmu FMU needs from its host (its binary does not link libpython).  Without it the host
 * relies on LD_PRELOAD=PATH.  The embedded interpreter finds numpy through PYTHONPATH.
 *
 * CONFIG is plain text written by the test (no XML here): one record a line, fields separated
 * by TABs, blank lines and lines starting with '#' ignored:
 *     fmi2_host_config  1
 *     clock       T0_NS  H_NS  N_STEPS
 *     instance    NAME  UNZIPPED_DIR  MODEL_IDENTIFIER  GUID          (in column order)
 *     parameter   INSTANCE  VR  Real|Integer|Boolean|String  VALUE    (in the order to set)
 *     output      INSTANCE  VR  COLUMN                                 (Real, in column order)
 *     connection  SRC_INSTANCE  SRC_VR  DST_INSTANCE  DST_VR           (Real output -> input)
 *     order       INSTANCE  INSTANCE ...                               (the step order)
 *
 * The run (cosim/engine/master.py, simulate):
 *     t_k = (T0_NS + k H_NS) / 1e9, h_k = t_(k+1) - t_k, stop = t_N
 *     each instance (instance order): fmi2Instantiate(loggingOn), fmi2SetupExperiment(start,
 *         stop), its parameters
 *     each instance (step order): fmi2EnterInitializationMode
 *     repeat N_INSTANCES times: get every output, then set every input from them
 *     each instance (step order): fmi2ExitInitializationMode; then get every output -> row 0
 *     k = 0 .. N-1: set every input from the outputs of t_k; fmi2DoStep(t_k, h_k) for every
 *         instance; get every output -> row k+1
 *     fmi2Terminate and fmi2FreeInstance for every instance, then unload the binaries.
 *
 * Every fmi2Status is checked: a status above fmi2Warning, a non-finite output, a bad
 * configuration or a binary that does not load prints one line and exits non-zero (1 for a
 * failure of the run, 2 for a bad command line or configuration).  FMU log messages go to
 * stderr.
 */
#define _XOPEN_SOURCE 700 /* POSIX.1-2008 with XSI: getline, realpath */

#include <dlfcn.h>
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ---- the FMI 2.0 types and function types this host uses (from fmi2TypesPlatform.h,
 *      fmi2FunctionTypes.h) ------------------------------------------------------------------ */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef const char *fmi2String;
#define fmi2True 1
#define fmi2False 0

typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;

typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status,
                                   fmi2String, fmi2String, ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void *);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);

typedef struct {
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory allocateMemory;
    fmi2CallbackFreeMemory freeMemory;
    fmi2StepFinished stepFinished;
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

typedef const char *(*fmi2GetVersionTYPE)(void);
typedef fmi2Component (*fmi2InstantiateTYPE)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                             const fmi2CallbackFunctions *, fmi2Boolean,
                                             fmi2Boolean);
typedef void (*fmi2FreeInstanceTYPE)(fmi2Component);
typedef fmi2Status (*fmi2SetupExperimentTYPE)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real,
                                              fmi2Boolean, fmi2Real);
typedef fmi2Status (*fmi2EnterInitializationModeTYPE)(fmi2Component);
typedef fmi2Status (*fmi2ExitInitializationModeTYPE)(fmi2Component);
typedef fmi2Status (*fmi2TerminateTYPE)(fmi2Component);
typedef fmi2Status (*fmi2GetRealTYPE)(fmi2Component, const fmi2ValueReference *, size_t,
                                      fmi2Real *);
typedef fmi2Status (*fmi2SetRealTYPE)(fmi2Component, const fmi2ValueReference *, size_t,
                                      const fmi2Real *);
typedef fmi2Status (*fmi2SetIntegerTYPE)(fmi2Component, const fmi2ValueReference *, size_t,
                                         const fmi2Integer *);
typedef fmi2Status (*fmi2SetBooleanTYPE)(fmi2Component, const fmi2ValueReference *, size_t,
                                         const fmi2Boolean *);
typedef fmi2Status (*fmi2SetStringTYPE)(fmi2Component, const fmi2ValueReference *, size_t,
                                        const fmi2String *);
typedef fmi2Status (*fmi2DoStepTYPE)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);

static const char *const STATUS_NAMES[] = {"OK", "Warning", "Discard", "Error", "Fatal",
                                           "Pending"};

static const char *status_name(int status)
{
    return status >= 0 && status <= fmi2Pending ? STATUS_NAMES[status] : "unknown status";
}

/* ---- the system --------------------------------------------------------------------------- */
typedef struct {
    fmi2ValueReference vr;
    char type;      /* 'R', 'I', 'B', 'S' */
    char *value;
} Parameter;

typedef struct {
    char *name, *dir, *model_id, *guid;
    char *resource_uri;
    void *lib;
    fmi2CallbackFunctions callbacks;  /* alive until fmi2FreeInstance: it is the FMU's */
    fmi2Component comp;
    int initialized;                  /* entered initialization mode: terminate before free */
    char last_error[512];             /* last line of the last message above fmi2Warning */

    fmi2InstantiateTYPE instantiate;
    fmi2FreeInstanceTYPE free_instance;
    fmi2SetupExperimentTYPE setup_experiment;
    fmi2EnterInitializationModeTYPE enter_init;
    fmi2ExitInitializationModeTYPE exit_init;
    fmi2TerminateTYPE terminate;
    fmi2GetRealTYPE get_real;
    fmi2SetRealTYPE set_real;
    fmi2SetIntegerTYPE set_integer;
    fmi2SetBooleanTYPE set_boolean;
    fmi2SetStringTYPE set_string;
    fmi2DoStepTYPE do_step;

    Parameter *params;
    size_t n_params;
    fmi2ValueReference *out_vr;  /* outputs, read in one fmi2GetReal */
    size_t *out_col;             /* their columns in the current row (0-based, without time) */
    double *out_buf;
    size_t n_out;
    fmi2ValueReference *in_vr;   /* connected inputs, set in one fmi2SetReal */
    size_t *in_src;              /* the column each one takes its value from */
    double *in_buf;
    size_t n_in;
} Instance;

typedef struct {
    long long t0_ns, h_ns, n_steps;
    int have_clock;
    Instance *inst;
    size_t n_inst;
    size_t *order;    /* instance indices in step order */
    size_t n_order;
    char **columns;   /* output column names, column order */
    size_t n_cols;
} System;

static void die_oom(void)
{
    fputs("fmi2_host: out of memory\n", stderr);
    exit(1);
}

static void *xrealloc(void *p, size_t n)
{
    void *q = realloc(p, n ? n : 1);
    if (!q) die_oom();
    return q;
}

static char *xstrdup(const char *s)
{
    char *d = malloc(strlen(s) + 1);
    if (!d) die_oom();
    return strcpy(d, s);
}

/* ---- the logger: every message to stderr; the instance keeps the last error line ---------- */
static void logger(fmi2ComponentEnvironment env, fmi2String instance_name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    Instance *inst = (Instance *)env;
    const char *text = message ? message : "";
    /* The message is printed as text, not used as a format: pythonfmu passes Python text that
     * may contain '%' and no arguments. */
    fprintf(stderr, "[%s] %s (%s): %s\n", status_name(status),
            instance_name ? instance_name : "?", category ? category : "", text);
    if (inst && status >= fmi2Discard && status != fmi2Pending && *text) {
        /* the last non-empty line: the FMU's own reason under pythonfmu's traceback */
        const char *end = text + strlen(text), *start;
        while (end > text && (end[-1] == '\n' || end[-1] == '\r' || end[-1] == ' ')) end--;
        start = end;
        while (start > text && start[-1] != '\n') start--;
        while (start < end && (*start == ' ' || *start == '\t')) start++;
        if (end > start) {
            size_t n = (size_t)(end - start);
            if (n >= sizeof inst->last_error) n = sizeof inst->last_error - 1;
            memcpy(inst->last_error, start, n);
            inst->last_error[n] = '\0';
        }
    }
}

/* One line for a failed call: the FMU's last error message, else the status. */
static int fail(Instance *inst, const char *call, double t, int status)
{
    fprintf(stderr, "fmi2_host: %s.%s failed at t=%.9g s: %s\n", inst->name, call, t,
            inst->last_error[0] ? inst->last_error : status_name(status));
    return 1;
}

#define CHECK(inst, call, t, expr)                                 \
    do {                                                           \
        int status_ = (int)(expr);                                 \
        if (status_ > fmi2Warning) return fail(inst, call, t, status_); \
    } while (0)

/* ---- configuration ------------------------------------------------------------------------ */
static int config_error(const char *path, long line, const char *what)
{
    fprintf(stderr, "fmi2_host: %s:%ld: %s\n", path, line, what);
    return 2;
}

static size_t split_tabs(char *line, char **fields, size_t max)
{
    size_t n = 0;
    char *p = line;
    while (n < max) {
        fields[n++] = p;
        p = strchr(p, '\t');
        if (!p) break;
        *p++ = '\0';
    }
    return n;
}

static int find_instance(const System *sys, const char *name, size_t *index)
{
    size_t i;
    for (i = 0; i < sys->n_inst; i++)
        if (strcmp(sys->inst[i].name, name) == 0) {
            *index = i;
            return 1;
        }
    return 0;
}

static int parse_vr(const char *text, fmi2ValueReference *vr)
{
    char *end;
    unsigned long v;
    errno = 0;
    v = strtoul(text, &end, 10);
    if (errno || end == text || *end || v > UINT_MAX || text[0] == '-') return 0;
    *vr = (fmi2ValueReference)v;
    return 1;
}

static int parse_ll(const char *text, long long *value)
{
    char *end;
    errno = 0;
    *value = strtoll(text, &end, 10);
    return !errno && end != text && !*end;
}

/* The resource location fmpy passes: pathlib.Path(dir, "resources").as_uri(), i.e. file://
 * and the absolute path percent-encoded (letters, digits, "_.-~/" kept).  It must name the
 * resources/ folder: pythonfmu crashes on the unzipped root. */
static char *resource_uri(const char *dir)
{
    static const char keep[] = "_.-~/";
    static const char hex[] = "0123456789ABCDEF";
    char *abs = realpath(dir, NULL), *uri, *q;
    const char *p;
    if (!abs) return NULL;
    uri = xrealloc(NULL, strlen("file://") + 3 * strlen(abs) + strlen("/resources") + 1);
    q = uri + sprintf(uri, "file://");
    for (p = abs; *p; p++) {
        unsigned char c = (unsigned char)*p;
        if ((c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9')
            || strchr(keep, c)) {
            *q++ = (char)c;
        } else {
            *q++ = '%';
            *q++ = hex[c >> 4];
            *q++ = hex[c & 15];
        }
    }
    strcpy(q, "/resources");
    free(abs);
    return uri;
}

static int read_config(const char *path, System *sys)
{
    FILE *f = fopen(path, "r");
    char *line = NULL, *fields[64];
    size_t cap = 0, n, i, j;
    long lineno = 0;
    ssize_t len;
    int rc = 0, have_header = 0;
    if (!f) {
        fprintf(stderr, "fmi2_host: cannot open %s: %s\n", path, strerror(errno));
        return 2;
    }
    while (rc == 0 && (len = getline(&line, &cap, f)) != -1) {
        lineno++;
        while (len > 0 && (line[len - 1] == '\n' || line[len - 1] == '\r')) line[--len] = '\0';
        if (len == 0 || line[0] == '#') continue;
        n = split_tabs(line, fields, 64);
        if (!have_header) {
            if (strcmp(fields[0], "fmi2_host_config") != 0 || n != 2
                || strcmp(fields[1], "1") != 0)
                rc = config_error(path, lineno, "expected 'fmi2_host_config<TAB>1' first");
            have_header = 1;
        } else if (strcmp(fields[0], "clock") == 0) {
            if (n != 4 || !parse_ll(fields[1], &sys->t0_ns) || !parse_ll(fields[2], &sys->h_ns)
                || !parse_ll(fields[3], &sys->n_steps) || sys->h_ns <= 0 || sys->n_steps < 1)
                rc = config_error(path, lineno, "clock: expected T0_NS H_NS>0 N_STEPS>0");
            sys->have_clock = 1;
        } else if (strcmp(fields[0], "instance") == 0) {
            Instance *inst;
            if (n != 5 || !*fields[1] || find_instance(sys, fields[1], &i)) {
                rc = config_error(path, lineno, "instance: expected NAME DIR MODEL_ID GUID "
                                                "with a new name");
                break;
            }
            sys->inst = xrealloc(sys->inst, (sys->n_inst + 1) * sizeof *sys->inst);
            inst = &sys->inst[sys->n_inst++];
            memset(inst, 0, sizeof *inst);
            inst->name = xstrdup(fields[1]);
            inst->dir = xstrdup(fields[2]);
            inst->model_id = xstrdup(fields[3]);
            inst->guid = xstrdup(fields[4]);
        } else if (strcmp(fields[0], "parameter") == 0) {
            Parameter *p;
            Instance *inst;
            if (n != 5 || !find_instance(sys, fields[1], &i)) {
                rc = config_error(path, lineno, "parameter: expected a known INSTANCE, VR, "
                                                "TYPE, VALUE");
                break;
            }
            inst = &sys->inst[i];
            inst->params = xrealloc(inst->params, (inst->n_params + 1) * sizeof *inst->params);
            p = &inst->params[inst->n_params++];
            p->value = xstrdup(fields[4]);
            p->type = strcmp(fields[3], "Real") == 0      ? 'R'
                      : strcmp(fields[3], "Integer") == 0 ? 'I'
                      : strcmp(fields[3], "Boolean") == 0 ? 'B'
                      : strcmp(fields[3], "String") == 0  ? 'S'
                                                          : 0;
            if (!parse_vr(fields[2], &p->vr) || !p->type)
                rc = config_error(path, lineno, "parameter: bad VR or TYPE (Real, Integer, "
                                                "Boolean, String)");
        } else if (strcmp(fields[0], "output") == 0) {
            Instance *inst;
            fmi2ValueReference vr;
            if (n != 4 || !find_instance(sys, fields[1], &i) || !parse_vr(fields[2], &vr)
                || !*fields[3]) {
                rc = config_error(path, lineno, "output: expected a known INSTANCE, VR, "
                                                "COLUMN");
                break;
            }
            inst = &sys->inst[i];
            inst->out_vr = xrealloc(inst->out_vr, (inst->n_out + 1) * sizeof *inst->out_vr);
            inst->out_col = xrealloc(inst->out_col, (inst->n_out + 1) * sizeof *inst->out_col);
            inst->out_vr[inst->n_out] = vr;
            inst->out_col[inst->n_out++] = sys->n_cols;
            sys->columns = xrealloc(sys->columns, (sys->n_cols + 1) * sizeof *sys->columns);
            sys->columns[sys->n_cols++] = xstrdup(fields[3]);
        } else if (strcmp(fields[0], "connection") == 0) {
            Instance *src, *dst;
            fmi2ValueReference src_vr, dst_vr;
            size_t col = (size_t)-1;
            if (n != 5 || !find_instance(sys, fields[1], &i) || !parse_vr(fields[2], &src_vr)
                || !find_instance(sys, fields[3], &j) || !parse_vr(fields[4], &dst_vr)) {
                rc = config_error(path, lineno, "connection: expected SRC SRC_VR DST DST_VR "
                                                "of known instances");
                break;
            }
            src = &sys->inst[i];
            dst = &sys->inst[j];
            for (i = 0; i < src->n_out; i++)
                if (src->out_vr[i] == src_vr) col = src->out_col[i];
            if (col == (size_t)-1) {
                rc = config_error(path, lineno, "connection: the source is not a listed "
                                                "output (list outputs first)");
                break;
            }
            for (i = 0; i < dst->n_in; i++)
                if (dst->in_vr[i] == dst_vr) col = (size_t)-1;
            if (col == (size_t)-1) {
                rc = config_error(path, lineno, "connection: this input is connected twice");
                break;
            }
            dst->in_vr = xrealloc(dst->in_vr, (dst->n_in + 1) * sizeof *dst->in_vr);
            dst->in_src = xrealloc(dst->in_src, (dst->n_in + 1) * sizeof *dst->in_src);
            dst->in_vr[dst->n_in] = dst_vr;
            dst->in_src[dst->n_in++] = col;
        } else if (strcmp(fields[0], "order") == 0) {
            sys->order = xrealloc(sys->order, (n - 1) * sizeof *sys->order);
            sys->n_order = 0;
            for (i = 1; i < n && rc == 0; i++) {
                size_t k;
                if (!find_instance(sys, fields[i], &k)) {
                    rc = config_error(path, lineno, "order: unknown instance");
                    break;
                }
                for (j = 0; j < sys->n_order; j++)
                    if (sys->order[j] == k) rc = config_error(path, lineno, "order: repeated");
                sys->order[sys->n_order++] = k;
            }
        } else {
            rc = config_error(path, lineno, "unknown record");
        }
    }
    free(line);
    fclose(f);
    if (rc) return rc;
    if (!have_header || !sys->have_clock || sys->n_inst == 0)
        return config_error(path, lineno, "needs the header, a clock and an instance");
    if (sys->n_order != sys->n_inst)
        return config_error(path, lineno, "order must name every instance once");
    for (i = 0; i < sys->n_inst; i++) {
        Instance *inst = &sys->inst[i];
        inst->out_buf = xrealloc(NULL, inst->n_out * sizeof *inst->out_buf);
        inst->in_buf = xrealloc(NULL, inst->n_in * sizeof *inst->in_buf);
    }
    return 0;
}

/* ---- loading ------------------------------------------------------------------------------ */
/* C99 cannot convert void * to a function pointer: copy the bits (POSIX guarantees they fit). */
static int load_symbol(Instance *inst, const char *name, void *fn_ptr)
{
    void *sym = dlsym(inst->lib, name);
    if (!sym) {
        fprintf(stderr, "fmi2_host: %s: the binary has no %s\n", inst->name, name);
        return 0;
    }
    memcpy(fn_ptr, &sym, sizeof sym);
    return 1;
}

/* Whether libpython's symbols are in the global scope (LD_PRELOAD or --libpython). */
static int python_is_global(void)
{
    void *self = dlopen(NULL, RTLD_NOW);
    int found = self && dlsym(self, "Py_IsInitialized") != NULL;
    if (self) dlclose(self);
    return found;
}

static int load(Instance *inst)
{
    char *path;
    fmi2GetVersionTYPE get_version;
    const char *version;
    int ok = 1;
    path = xrealloc(NULL, strlen(inst->dir) + strlen(inst->model_id) + 32);
    sprintf(path, "%s/binaries/linux64/%s.so", inst->dir, inst->model_id);
    inst->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!inst->lib) {
        /* copied: python_is_global's dlopen/dlsym overwrite dlerror's buffer */
        const char *err = dlerror();
        char reason[1024];
        snprintf(reason, sizeof reason, "%s", err ? err : "?");
        fprintf(stderr, "fmi2_host: %s: cannot load %s: %s%s\n", inst->name, path, reason,
                python_is_global() ? ""
                                   : " (libpython is not loaded: pass --libpython PATH or set "
                                     "LD_PRELOAD=PATH; see python -m cosim host-env)");
        free(path);
        return 0;
    }
    free(path);
    ok = ok && load_symbol(inst, "fmi2GetVersion", &get_version);
    ok = ok && load_symbol(inst, "fmi2Instantiate", &inst->instantiate);
    ok = ok && load_symbol(inst, "fmi2FreeInstance", &inst->free_instance);
    ok = ok && load_symbol(inst, "fmi2SetupExperiment", &inst->setup_experiment);
    ok = ok && load_symbol(inst, "fmi2EnterInitializationMode", &inst->enter_init);
    ok = ok && load_symbol(inst, "fmi2ExitInitializationMode", &inst->exit_init);
    ok = ok && load_symbol(inst, "fmi2Terminate", &inst->terminate);
    ok = ok && load_symbol(inst, "fmi2GetReal", &inst->get_real);
    ok = ok && load_symbol(inst, "fmi2SetReal", &inst->set_real);
    ok = ok && load_symbol(inst, "fmi2SetInteger", &inst->set_integer);
    ok = ok && load_symbol(inst, "fmi2SetBoolean", &inst->set_boolean);
    ok = ok && load_symbol(inst, "fmi2SetString", &inst->set_string);
    ok = ok && load_symbol(inst, "fmi2DoStep", &inst->do_step);
    if (!ok) return 0;
    version = get_version();
    if (!version || strcmp(version, "2.0") != 0) {
        fprintf(stderr, "fmi2_host: %s: fmi2GetVersion() is %s, not 2.0\n", inst->name,
                version ? version : "NULL");
        return 0;
    }
    return 1;
}

/* ---- the run ------------------------------------------------------------------------------ */
static int set_parameter(Instance *inst, const Parameter *p, double t)
{
    char *end = NULL, call[64];
    int status;
    sprintf(call, "set%s(vr %u)",
            p->type == 'R' ? "Real" : p->type == 'I' ? "Integer"
                                  : p->type == 'B' ? "Boolean" : "String", p->vr);
    errno = 0;
    if (p->type == 'R') {
        fmi2Real v = strtod(p->value, &end);
        if (errno || end == p->value || *end || !isfinite(v)) goto bad;
        status = inst->set_real(inst->comp, &p->vr, 1, &v);
    } else if (p->type == 'I') {
        long v = strtol(p->value, &end, 10);
        fmi2Integer iv;
        if (errno || end == p->value || *end || v < INT_MIN || v > INT_MAX) goto bad;
        iv = (fmi2Integer)v;
        status = inst->set_integer(inst->comp, &p->vr, 1, &iv);
    } else if (p->type == 'B') {
        fmi2Boolean v;
        if (strcmp(p->value, "1") == 0 || strcmp(p->value, "true") == 0) v = fmi2True;
        else if (strcmp(p->value, "0") == 0 || strcmp(p->value, "false") == 0) v = fmi2False;
        else goto bad;
        status = inst->set_boolean(inst->comp, &p->vr, 1, &v);
    } else {
        fmi2String v = p->value;
        status = inst->set_string(inst->comp, &p->vr, 1, &v);
    }
    CHECK(inst, call, t, status);
    return 0;
bad:
    fprintf(stderr, "fmi2_host: %s.%s: %s is not a valid value\n", inst->name, call, p->value);
    return 2;
}

static int get_outputs(Instance *inst, double *current, double t, const char *call)
{
    size_t i;
    if (inst->n_out == 0) return 0;
    CHECK(inst, "getReal", t, inst->get_real(inst->comp, inst->out_vr, inst->n_out,
                                             inst->out_buf));
    for (i = 0; i < inst->n_out; i++) {
        if (!isfinite(inst->out_buf[i])) {
            fprintf(stderr, "fmi2_host: %s.%s failed at t=%.9g s: non-finite output vr %u = "
                            "%g\n", inst->name, call, t, inst->out_vr[i], inst->out_buf[i]);
            return 1;
        }
        current[inst->out_col[i]] = inst->out_buf[i];
    }
    return 0;
}

static int set_inputs(Instance *inst, const double *current, double t)
{
    size_t i;
    if (inst->n_in == 0) return 0;
    for (i = 0; i < inst->n_in; i++) inst->in_buf[i] = current[inst->in_src[i]];
    CHECK(inst, "setReal", t, inst->set_real(inst->comp, inst->in_vr, inst->n_in,
                                             inst->in_buf));
    return 0;
}

static void write_row(FILE *out, double t, const double *current, size_t n)
{
    size_t i;
    fprintf(out, "%.17g", t);
    for (i = 0; i < n; i++) fprintf(out, ",%.17g", current[i]);
    fputc('\n', out);
}

static int run(System *sys, FILE *out, double *current)
{
    const long long n = sys->n_steps;
    const double start = (double)sys->t0_ns / 1e9;
    const double stop = (double)(sys->t0_ns + n * sys->h_ns) / 1e9;
    double t = start;
    size_t i, r;
    long long k;
    int rc;

    for (i = 0; i < sys->n_inst; i++) {
        Instance *inst = &sys->inst[i];
        size_t p;
        if (!load(inst)) return 1;
        inst->resource_uri = resource_uri(inst->dir);
        if (!inst->resource_uri) {
            fprintf(stderr, "fmi2_host: %s: %s: %s\n", inst->name, inst->dir, strerror(errno));
            return 1;
        }
        inst->callbacks.logger = logger;
        inst->callbacks.allocateMemory = calloc;
        inst->callbacks.freeMemory = free;
        inst->callbacks.stepFinished = NULL;
        inst->callbacks.componentEnvironment = inst;
        inst->comp = inst->instantiate(inst->name, fmi2CoSimulation, inst->guid,
                                       inst->resource_uri, &inst->callbacks, fmi2False,
                                       fmi2True);
        if (!inst->comp) return fail(inst, "instantiate", t, fmi2Error);
        CHECK(inst, "setupExperiment", t,
              inst->setup_experiment(inst->comp, fmi2False, 0.0, start, fmi2True, stop));
        for (p = 0; p < inst->n_params; p++)
            if ((rc = set_parameter(inst, &inst->params[p], t)) != 0) return rc;
    }
    for (i = 0; i < sys->n_order; i++) {
        Instance *inst = &sys->inst[sys->order[i]];
        CHECK(inst, "enterInitializationMode", t, inst->enter_init(inst->comp));
        inst->initialized = 1;
    }
    /* input propagation: once per instance, so that a chain of direct feedthroughs settles */
    for (r = 0; r < sys->n_order; r++) {
        for (i = 0; i < sys->n_order; i++)
            if ((rc = get_outputs(&sys->inst[sys->order[i]], current, t,
                                  "enterInitializationMode")) != 0) return rc;
        for (i = 0; i < sys->n_order; i++)
            if ((rc = set_inputs(&sys->inst[sys->order[i]], current, t)) != 0) return rc;
    }
    for (i = 0; i < sys->n_order; i++) {
        Instance *inst = &sys->inst[sys->order[i]];
        CHECK(inst, "exitInitializationMode", t, inst->exit_init(inst->comp));
    }
    for (i = 0; i < sys->n_order; i++)
        if ((rc = get_outputs(&sys->inst[sys->order[i]], current, t,
                              "exitInitializationMode")) != 0) return rc;
    write_row(out, t, current, sys->n_cols);

    /* Jacobi: every instance steps from t_k with its inputs as of t_k */
    for (k = 0; k < n; k++) {
        const double t_next = (double)(sys->t0_ns + (k + 1) * sys->h_ns) / 1e9;
        double h;
        t = (double)(sys->t0_ns + k * sys->h_ns) / 1e9;
        h = t_next - t;
        for (i = 0; i < sys->n_order; i++)
            if ((rc = set_inputs(&sys->inst[sys->order[i]], current, t)) != 0) return rc;
        for (i = 0; i < sys->n_order; i++) {
            Instance *inst = &sys->inst[sys->order[i]];
            CHECK(inst, "doStep", t, inst->do_step(inst->comp, t, h, fmi2True));
        }
        for (i = 0; i < sys->n_order; i++)
            if ((rc = get_outputs(&sys->inst[sys->order[i]], current, t, "doStep")) != 0)
                return rc;
        write_row(out, t_next, current, sys->n_cols);
    }
    return 0;
}

/* Terminate and free every instance first, then unload the binaries: the first pythonfmu
 * binary loaded owns the interpreter and finalizes it when it is unloaded. */
static void release(System *sys)
{
    size_t i, j;
    for (i = 0; i < sys->n_inst; i++) {
        Instance *inst = &sys->inst[i];
        if (inst->comp) {
            if (inst->initialized && inst->terminate(inst->comp) > fmi2Warning)
                fprintf(stderr, "fmi2_host: %s.terminate failed (ignored)\n", inst->name);
            inst->free_instance(inst->comp);
            inst->comp = NULL;
        }
    }
    for (i = sys->n_inst; i-- > 0;) {
        Instance *inst = &sys->inst[i];
        if (inst->lib) dlclose(inst->lib);
        for (j = 0; j < inst->n_params; j++) free(inst->params[j].value);
        free(inst->params);
        free(inst->name);
        free(inst->dir);
        free(inst->model_id);
        free(inst->guid);
        free(inst->resource_uri);
        free(inst->out_vr);
        free(inst->out_col);
        free(inst->out_buf);
        free(inst->in_vr);
        free(inst->in_src);
        free(inst->in_buf);
    }
    for (i = 0; i < sys->n_cols; i++) free(sys->columns[i]);
    free(sys->columns);
    free(sys->inst);
    free(sys->order);
}

static int usage(void)
{
    fputs("usage: fmi2_host [--libpython PATH] CONFIG OUT.csv\n", stderr);
    return 2;
}

int main(int argc, char **argv)
{
    const char *libpython = NULL, *config, *out_path;
    void *python = NULL;
    System sys;
    FILE *out;
    double *current;
    size_t i;
    int argi = 1, rc;

    if (argc > 2 && strcmp(argv[1], "--libpython") == 0) {
        libpython = argv[2];
        argi = 3;
    }
    if (argc - argi != 2 || argv[argi][0] == '-') return usage();
    config = argv[argi];
    out_path = argv[argi + 1];

    memset(&sys, 0, sizeof sys);
    if ((rc = read_config(config, &sys)) != 0) {
        release(&sys);
        return rc;
    }
    if (libpython) {
        /* RTLD_GLOBAL: the FMU binaries, loaded later, take Python's symbols from here */
        python = dlopen(libpython, RTLD_NOW | RTLD_GLOBAL);
        if (!python) {
            const char *err = dlerror();
            fprintf(stderr, "fmi2_host: cannot load libpython %s: %s\n", libpython,
                    err ? err : "?");
            release(&sys);
            return 1;
        }
    }
    out = fopen(out_path, "w");
    if (!out) {
        fprintf(stderr, "fmi2_host: cannot write %s: %s\n", out_path, strerror(errno));
        release(&sys);
        if (python) dlclose(python);
        return 2;
    }
    fputs("time", out);
    for (i = 0; i < sys.n_cols; i++) fprintf(out, ",%s", sys.columns[i]);
    fputc('\n', out);
    current = xrealloc(NULL, sys.n_cols * sizeof *current);
    for (i = 0; i < sys.n_cols; i++) current[i] = 0.0;

    rc = run(&sys, out, current);   /* the rows so far stay in the file on a failure */

    if (fclose(out) != 0 && rc == 0) {
        fprintf(stderr, "fmi2_host: cannot write %s: %s\n", out_path, strerror(errno));
        rc = 1;
    }
    free(current);
    release(&sys);
    if (python) dlclose(python);
    return rc;
}
