/*
 * FMI 2.0 wrapper (Model Exchange and Co-Simulation) of a cabledamp FMU: the same file for every
 * model.  What depends on the model (the variable layout, start values, kinds and nominals, the
 * CasADi functions, the controller's sample time, the event indicators) is in
 * cabledamp_fmu_config.h, rendered for each FMU, whose comment describes that model.
 *
 * Every Real variable lives in r[value reference]; the blocks of r are laid out so that the
 * CasADi functions read and write them in place.  Co-Simulation integrates with the classical
 * RK4, inputs held over the communication step, in equal substeps no longer than r[CD_HMAX]
 * (split at the controller's sample instants in a closed loop, CD_CLOSED_LOOP).  Model Exchange
 * has CD_NZ event indicators when the model has sign/max nodes (see the configuration).
 *
 * CD_CONTROLLER_ONLY (the controller FMU, Co-Simulation only): no plant; the inputs are the
 * measurements y, and fmi2DoStep runs the generated controller API (cabledamp_controller.h) once
 * per Ts of the communication step, the inputs held; a step that is not a whole multiple of Ts
 * is refused.  The API's integer fault flag and count are Integer outputs, its fault reset a
 * Boolean input.
 *
 * No heap allocation of its own: the instance and its work arrays come from the host's
 * allocateMemory callback and go back through freeMemory.
 */
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
/* the model: its CasADi header, sizes, value references, start values, kinds and nominals */
#include "cabledamp_fmu_config.h"

#ifndef CD_NONFINITE_INPUTS
#define CD_NONFINITE_INPUTS 0 /* 1: an input may be set to NaN or +-inf (a sensor fault) */
#endif

typedef int (*cd_casadi_fn)(const casadi_real **arg, casadi_real **res, casadi_int *iw,
                            casadi_real *w, int mem);
typedef int (*cd_casadi_work)(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw,
                              casadi_int *sz_w);

static const cd_casadi_work cd_work_fns[CD_NFUN] = { CD_WORK_FNS };

/* kinds of variables: what fmi2SetReal may change, and when */
enum { K_STATE, K_DER, K_INPUT, K_TUNABLE, K_FIXED, K_CALC, K_DSTATE, K_CONST };

typedef enum {
    PH_INSTANTIATED,
    PH_INIT,
    PH_EVENT,      /* Model Exchange: event mode */
    PH_CONTINUOUS, /* Model Exchange: continuous-time mode */
    PH_STEP,       /* Co-Simulation: ready for fmi2DoStep */
    PH_TERMINATED,
    PH_ERROR
} cd_phase;

/* everything fmi2GetFMUstate saves */
typedef struct {
    double r[CD_NR];
    double time;
    double t0;
    long k_next; /* index of the next controller sample (closed loop) */
    int phase;
#ifdef CD_NZ
    double mode[CD_NZ]; /* Model Exchange: the switches' modes, changed only at events */
#endif
#ifdef CD_CONTROLLER_ONLY
    CD_API_T ctl; /* the controller API's state (its arg/res are set per call) */
    fmi2Boolean fault_reset;    /* input: reset the fault count before each fmi2DoStep */
#endif
} cd_data;

typedef struct {
    cd_data d;
    fmi2Type type;
    fmi2Boolean logging;
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory alloc;
    fmi2CallbackFreeMemory release;
    fmi2ComponentEnvironment env;
    char *name;
    const casadi_real **arg;
    casadi_real **res;
    casadi_int *iw;
    casadi_real *w;
#ifndef CD_CONTROLLER_ONLY
    double xtmp[CD_NX];
    double tmp[CD_NX];
#endif
} cd_instance;

static void cd_log(cd_instance *c, fmi2Status status, const char *category, const char *msg)
{
    if (c->logger && (c->logging || status >= fmi2Warning)) {
        c->logger(c->env, c->name ? c->name : CD_MODEL_IDENTIFIER, status, category, "%s",
                  msg);
    }
}

static fmi2Status cd_fail(cd_instance *c, const char *msg)
{
    cd_log(c, fmi2Error, "logStatusError", msg);
    return fmi2Error;
}

#ifndef CD_CONTROLLER_ONLY
static int cd_call(cd_instance *c, cd_casadi_fn f)
{
    return f(c->arg, c->res, c->iw, c->w, 0);
}

/* xdot = f(x, u, d, p); with event indicators, in Model Exchange after initialization
 * f(x, u, d, p, mode) */
static int cd_ode(cd_instance *c, const double *x, double *xdot)
{
    c->arg[0] = x;
    c->arg[1] = c->d.r + CD_U;
    c->arg[2] = c->d.r + CD_D;
    c->arg[3] = c->d.r + CD_P;
    c->res[0] = xdot;
#ifdef CD_NZ
    if (c->type == fmi2ModelExchange &&
        (c->d.phase == PH_EVENT || c->d.phase == PH_CONTINUOUS)) {
        c->arg[4] = c->d.mode;
        return cd_call(c, CD_FN_ODE_MODES);
    }
#endif
    return cd_call(c, CD_FN_ODE);
}
#ifdef CD_NZ

/* the switches at the current state and modes: arguments g, and gdot = a + b sign */
static int cd_switching(cd_instance *c, double *g, double *a, double *b)
{
    c->arg[0] = c->d.r + CD_X;
    c->arg[1] = c->d.r + CD_U;
    c->arg[2] = c->d.r + CD_D;
    c->arg[3] = c->d.r + CD_P;
    c->arg[4] = c->d.mode;
    c->res[0] = g;
    c->res[1] = a;
    c->res[2] = b;
    return cd_call(c, CD_FN_SWITCHING);
}

/* a sign's argument within this of zero (relative to the state's nominal) is on the surface */
#define CD_SURFACE_TOL 1e-10

/* new modes at an event (init: at the end of initialization); *reset: a state was set to 0 */
static int cd_update_modes(cd_instance *c, int init, int *reset)
{
    double g[CD_NZ], a[CD_NZ], b[CD_NZ];
    int k, pass;
    *reset = 0;
    /* pass 0: the max switches (they enter a and b of the signs), pass 1: the signs */
    for (pass = 0; pass < 2; ++pass) {
        if (cd_switching(c, g, a, b)) return 1;
        for (k = 0; k < CD_NZ; ++k) {
            double tol, old = c->d.mode[k];
            if (cd_switch_kind[k] == 1) {
                if (pass == 0) {
                    if (g[k] > 0.0) c->d.mode[k] = 1.0;
                    else if (g[k] < 0.0) c->d.mode[k] = 0.0;
                    else if (init) c->d.mode[k] = 1.0;
                }
                continue;
            }
            if (pass == 0) continue;
            tol = CD_SURFACE_TOL * (cd_switch_state[k] >= 0 ? cd_nominal[cd_switch_state[k]] : 1.0);
            if (init) {
                if (fabs(g[k]) > tol) {
                    c->d.mode[k] = g[k] > 0.0 ? 1.0 : -1.0; /* starts slipping */
                    continue;
                }
            } else if (old == 0.0) {
                if (-b[k] - fabs(a[k]) >= 0.0) continue; /* stuck, and the friction holds */
                c->d.mode[k] = a[k] > 0.0 ? 1.0 : -1.0;  /* breaks away towards a */
                continue;
            } else if (g[k] * old > tol) {
                continue; /* slips on the same side */
            }
            /* on the surface g = 0: sticks where the friction can hold it, else slips towards a */
            if (b[k] < 0.0 && fabs(a[k]) <= -b[k]) c->d.mode[k] = 0.0;
            else c->d.mode[k] = a[k] > 0.0 ? 1.0 : -1.0;
            if (c->d.mode[k] == 0.0 && cd_switch_state[k] >= 0 &&
                c->d.r[CD_X + cd_switch_state[k]] != 0.0) {
                c->d.r[CD_X + cd_switch_state[k]] = 0.0;
                *reset = 1;
            }
        }
    }
    return 0;
}
#endif

/* one RK4 step of length h from r[CD_X], inputs held; result back into r[CD_X] */
static int cd_rk4(cd_instance *c, double h)
{
    int i;
    c->arg[0] = c->d.r + CD_X;
    c->arg[1] = c->d.r + CD_U;
    c->arg[2] = c->d.r + CD_D;
    c->arg[3] = c->d.r + CD_P;
    c->arg[4] = &h;
    c->res[0] = c->xtmp;
    if (cd_call(c, CD_FN_STEP)) return 1;
    for (i = 0; i < CD_NX; ++i) {
        if (!isfinite(c->xtmp[i])) return 2;
        c->d.r[CD_X + i] = c->xtmp[i];
    }
    return 0;
}

/* calculated outputs [F_1, F_2, x_n_recorded] at the current state */
static int cd_forces(cd_instance *c)
{
    c->arg[0] = c->d.r + CD_X;
    c->arg[1] = c->d.r + CD_U;
    c->arg[2] = c->d.r + CD_D;
    c->arg[3] = c->d.r + CD_P;
    c->res[0] = c->d.r + CD_Q;
    return cd_call(c, CD_FN_FORCES);
}
#ifdef CD_CLOSED_LOOP

/* the controller: u = first output for the measured y and the state s; with update != 0 also
   s <- s_next and the sample counter advances past the current time.  The closed loop's
   controller function includes the I/O delay: s ends with the commands on their way to the
   drives and u is the oldest of them, so u does not depend on y */
static int cd_controller(cd_instance *c, int update)
{
    double y[CD_NY];
    double u[2];
    double s_next[CD_NS];
    int i;
    for (i = 0; i < CD_NY; ++i) y[i] = c->d.r[cd_y_vr[i]];
    c->arg[0] = y;
    c->arg[1] = c->d.r + CD_S;
    c->res[0] = u;
    c->res[1] = update ? s_next : NULL;
    if (cd_call(c, CD_FN_CONTROLLER)) return 1;
    if (!isfinite(u[0]) || !isfinite(u[1])) return 2;
    c->d.r[CD_U] = u[0];
    c->d.r[CD_U + 1] = u[1];
    if (update) {
        for (i = 0; i < CD_NS; ++i) c->d.r[CD_S + i] = s_next[i];
        c->d.k_next = (long)floor((c->d.time - c->d.t0) / CD_TS + 1e-9) + 1;
    }
    return 0;
}

static double cd_next_sample(const cd_instance *c)
{
    return c->d.t0 + (double)c->d.k_next * CD_TS;
}

static int cd_sample_due(const cd_instance *c, double t)
{
    return t >= cd_next_sample(c) - 1e-9 * CD_TS;
}
#endif

/* derivatives and calculated outputs (and, before the first sample, the controller's output) */
static fmi2Status cd_refresh(cd_instance *c)
{
#ifdef CD_CLOSED_LOOP
    /* before the first sample, and in Co-Simulation at a sample instant that the next
       fmi2DoStep takes (with the inputs set for it): the output the sample will give */
    if (c->d.phase == PH_INSTANTIATED || c->d.phase == PH_INIT ||
        (c->d.phase == PH_STEP && cd_sample_due(c, c->d.time))) {
        if (cd_controller(c, 0)) return cd_fail(c, "controller evaluation failed");
    }
#endif
    if (cd_ode(c, c->d.r + CD_X, c->d.r + CD_DX)) return cd_fail(c, "ode evaluation failed");
    if (cd_forces(c)) return cd_fail(c, "output evaluation failed");
    return fmi2OK;
}
#else /* CD_CONTROLLER_ONLY */

/* one sample of the controller API on the held inputs y = r[CD_Y ..]: u and s into r */
static int cd_sample(cd_instance *c)
{
    casadi_real u[CD_API_NU];
    int i;
    if (CD_API(update)(&c->d.ctl, c->d.r + CD_Y, u)) return 1;
    for (i = 0; i < CD_API_NU; ++i) c->d.r[CD_U + i] = u[i];
    for (i = 0; i < CD_API_NS; ++i) c->d.r[CD_S + i] = c->d.ctl.s[i];
    c->d.k_next += 1;
    return 0;
}

/* the outputs change only in fmi2DoStep */
static fmi2Status cd_refresh(cd_instance *c)
{
    (void)c;
    return fmi2OK;
}
#endif /* CD_CONTROLLER_ONLY */

static void cd_defaults(cd_instance *c)
{
    memcpy(c->d.r, cd_start, sizeof(cd_start));
    c->d.time = 0.0;
    c->d.t0 = 0.0;
    c->d.k_next = 0;
    c->d.phase = PH_INSTANTIATED;
#ifdef CD_NZ
    {
        int k;
        for (k = 0; k < CD_NZ; ++k) c->d.mode[k] = 1.0;
    }
#endif
#ifdef CD_CONTROLLER_ONLY
    CD_API(init)(&c->d.ctl, c->d.r + CD_S);
    c->d.fault_reset = fmi2False;
#endif
}

static void cd_release(cd_instance *c)
{
    fmi2CallbackFreeMemory release = c->release;
    if (c->name) release(c->name);
    if (c->arg) release((void *)c->arg);
    if (c->res) release(c->res);
    if (c->iw) release(c->iw);
    if (c->w) release(c->w);
    release(c);
}

/* ---------------------------------------------------------------- common functions */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    cd_instance *c = (cd_instance *)comp;
    (void)nCategories;
    (void)categories;
    if (!c) return fmi2Error;
    c->logging = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    cd_instance *c;
    casadi_int n_arg = 1, n_res = 1, n_iw = 1, n_w = 1;
    size_t len;
    int i;
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    if (!instanceName || !instanceName[0]) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, CD_MODEL_IDENTIFIER, fmi2Error,
                              "logStatusError", "fmi2Instantiate: missing instance name");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, CD_GUID) != 0) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                              "logStatusError", "fmi2Instantiate: wrong GUID %s, expected %s",
                              fmuGUID ? fmuGUID : "(null)", CD_GUID);
        return NULL;
    }
    c = (cd_instance *)functions->allocateMemory(1, sizeof(cd_instance));
    if (!c) return NULL;
    c->type = fmuType;
    c->logging = loggingOn;
    c->logger = functions->logger;
    c->alloc = functions->allocateMemory;
    c->release = functions->freeMemory;
    c->env = functions->componentEnvironment;
    c->name = NULL;
    c->arg = NULL;
    c->res = NULL;
    c->iw = NULL;
    c->w = NULL;
    for (i = 0; i < CD_NFUN; ++i) {
        casadi_int a = 0, r = 0, iw = 0, w = 0;
        cd_work_fns[i](&a, &r, &iw, &w);
        if (a > n_arg) n_arg = a;
        if (r > n_res) n_res = r;
        if (iw > n_iw) n_iw = iw;
        if (w > n_w) n_w = w;
    }
    len = strlen(instanceName) + 1;
    c->name = (char *)c->alloc(len, 1);
    c->arg = (const casadi_real **)c->alloc((size_t)n_arg, sizeof(const casadi_real *));
    c->res = (casadi_real **)c->alloc((size_t)n_res, sizeof(casadi_real *));
    c->iw = (casadi_int *)c->alloc((size_t)n_iw, sizeof(casadi_int));
    c->w = (casadi_real *)c->alloc((size_t)n_w, sizeof(casadi_real));
    if (!c->name || !c->arg || !c->res || !c->iw || !c->w) {
        cd_release(c);
        return NULL;
    }
    memcpy(c->name, instanceName, len);
    cd_defaults(c);
    return c;
}

void fmi2FreeInstance(fmi2Component comp)
{
    if (comp) cd_release((cd_instance *)comp);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    cd_instance *c = (cd_instance *)comp;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (!c) return fmi2Error;
    if (c->d.phase != PH_INSTANTIATED)
        return cd_fail(c, "fmi2SetupExperiment: only allowed after fmi2Instantiate");
    c->d.time = startTime;
    c->d.t0 = startTime;
    c->d.k_next = 0;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp)
{
    cd_instance *c = (cd_instance *)comp;
    if (!c) return fmi2Error;
    if (c->d.phase != PH_INSTANTIATED)
        return cd_fail(c, "fmi2EnterInitializationMode: only allowed after fmi2Instantiate");
    c->d.phase = PH_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp)
{
    cd_instance *c = (cd_instance *)comp;
    fmi2Status status;
    if (!c) return fmi2Error;
    if (c->d.phase != PH_INIT)
        return cd_fail(c, "fmi2ExitInitializationMode: not in initialization mode");
#ifdef CD_CONTROLLER_ONLY
    if (c->type != fmi2CoSimulation) return cd_fail(c, "the controller FMU is Co-Simulation only");
    CD_API(init)(&c->d.ctl, c->d.r + CD_S); /* from the states' start values */
#else
    if (!(c->d.r[CD_HMAX] > 0.0)) return cd_fail(c, "cs_max_step must be positive");
#endif
    status = cd_refresh(c); /* fixes the initial controller output (closed loop) */
    if (status != fmi2OK) return status;
#ifdef CD_NZ
    if (c->type == fmi2ModelExchange) {
        int reset;
        if (cd_update_modes(c, 1, &reset)) return cd_fail(c, "switch evaluation failed");
    }
#endif
    c->d.phase = (c->type == fmi2ModelExchange) ? PH_EVENT : PH_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp)
{
    cd_instance *c = (cd_instance *)comp;
    if (!c) return fmi2Error;
    c->d.phase = PH_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp)
{
    cd_instance *c = (cd_instance *)comp;
    if (!c) return fmi2Error;
    cd_defaults(c);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    cd_instance *c = (cd_instance *)comp;
    size_t i;
    if (!c) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) return cd_fail(c, "fmi2GetReal: null argument");
    if (nvr > 0 && cd_refresh(c) != fmi2OK) return fmi2Error;
    for (i = 0; i < nvr; ++i) {
        if (vr[i] >= CD_NR) return cd_fail(c, "fmi2GetReal: unknown value reference");
        value[i] = c->d.r[vr[i]];
    }
    return fmi2OK;
}

static int cd_settable(const cd_instance *c, unsigned char kind)
{
    int before_init = c->d.phase == PH_INSTANTIATED || c->d.phase == PH_INIT;
    switch (kind) {
    case K_INPUT:
        return c->d.phase != PH_TERMINATED && c->d.phase != PH_ERROR;
    case K_TUNABLE:
        return before_init || c->d.phase == PH_EVENT || c->d.phase == PH_STEP;
    case K_STATE:
    case K_DSTATE:
    case K_FIXED:
        return before_init;
    default:
        return 0;
    }
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    cd_instance *c = (cd_instance *)comp;
    size_t i;
    if (!c) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) return cd_fail(c, "fmi2SetReal: null argument");
    for (i = 0; i < nvr; ++i) {
        if (vr[i] >= CD_NR) return cd_fail(c, "fmi2SetReal: unknown value reference");
        if (!cd_settable(c, cd_kind[vr[i]]))
            return cd_fail(c, "fmi2SetReal: this variable cannot be set now");
        if (!isfinite(value[i]) && !(CD_NONFINITE_INPUTS && cd_kind[vr[i]] == K_INPUT))
            return cd_fail(c, "fmi2SetReal: value is not finite");
    }
    for (i = 0; i < nvr; ++i) c->d.r[vr[i]] = value[i];
    return fmi2OK;
}

#ifdef CD_CONTROLLER_ONLY
/* Integer outputs: the controller API's fault flag and count; Boolean input: the fault reset */
fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    cd_instance *c = (cd_instance *)comp;
    size_t i;
    if (!c) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) return cd_fail(c, "fmi2GetInteger: null argument");
    for (i = 0; i < nvr; ++i) {
        if (vr[i] == CD_VR_FAULT_FLAG)
            value[i] = (fmi2Integer)CD_API(fault_flag)(&c->d.ctl);
        else if (vr[i] == CD_VR_FAULT_COUNT)
            value[i] = (fmi2Integer)CD_API(fault_count)(&c->d.ctl);
        else
            return cd_fail(c, "fmi2GetInteger: unknown value reference");
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    (void)vr;
    (void)value;
    if (!comp) return fmi2Error;
    return nvr == 0 ? fmi2OK : cd_fail((cd_instance *)comp, "the Integer variables are outputs");
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    cd_instance *c = (cd_instance *)comp;
    size_t i;
    if (!c) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) return cd_fail(c, "fmi2GetBoolean: null argument");
    for (i = 0; i < nvr; ++i) {
        if (vr[i] != CD_VR_FAULT_RESET)
            return cd_fail(c, "fmi2GetBoolean: unknown value reference");
        value[i] = c->d.fault_reset;
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    cd_instance *c = (cd_instance *)comp;
    size_t i;
    if (!c) return fmi2Error;
    if (nvr > 0 && (!vr || !value)) return cd_fail(c, "fmi2SetBoolean: null argument");
    for (i = 0; i < nvr; ++i) {
        if (vr[i] != CD_VR_FAULT_RESET)
            return cd_fail(c, "fmi2SetBoolean: unknown value reference");
        if (!cd_settable(c, K_INPUT))
            return cd_fail(c, "fmi2SetBoolean: this variable cannot be set now");
    }
    for (i = 0; i < nvr; ++i) c->d.fault_reset = value[i] ? fmi2True : fmi2False;
    return fmi2OK;
}
#else
fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    (void)vr;
    (void)value;
    if (!comp) return fmi2Error;
    return nvr == 0 ? fmi2OK : cd_fail((cd_instance *)comp, "the FMU has no Integer variables");
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    (void)vr;
    (void)value;
    if (!comp) return fmi2Error;
    return nvr == 0 ? fmi2OK : cd_fail((cd_instance *)comp, "the FMU has no Integer variables");
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    (void)vr;
    (void)value;
    if (!comp) return fmi2Error;
    return nvr == 0 ? fmi2OK : cd_fail((cd_instance *)comp, "the FMU has no Boolean variables");
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    (void)vr;
    (void)value;
    if (!comp) return fmi2Error;
    return nvr == 0 ? fmi2OK : cd_fail((cd_instance *)comp, "the FMU has no Boolean variables");
}
#endif

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    (void)vr;
    (void)value;
    if (!comp) return fmi2Error;
    return nvr == 0 ? fmi2OK : cd_fail((cd_instance *)comp, "the FMU has no String variables");
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    (void)vr;
    (void)value;
    if (!comp) return fmi2Error;
    return nvr == 0 ? fmi2OK : cd_fail((cd_instance *)comp, "the FMU has no String variables");
}

/* FMU state: a copy of cd_data in memory from the host's allocateMemory */
fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *state)
{
    cd_instance *c = (cd_instance *)comp;
    if (!c || !state) return fmi2Error;
    if (!*state) {
        *state = c->alloc(1, sizeof(cd_data));
        if (!*state) return cd_fail(c, "fmi2GetFMUstate: out of memory");
    }
    memcpy(*state, &c->d, sizeof(cd_data));
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate state)
{
    cd_instance *c = (cd_instance *)comp;
    if (!c || !state) return fmi2Error;
    memcpy(&c->d, state, sizeof(cd_data));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *state)
{
    cd_instance *c = (cd_instance *)comp;
    if (!c || !state) return fmi2Error;
    if (*state) c->release(*state);
    *state = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate state, size_t *size)
{
    (void)state;
    if (!comp || !size) return fmi2Error;
    *size = sizeof(cd_data);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate state, fmi2Byte bytes[],
                                 size_t size)
{
    cd_instance *c = (cd_instance *)comp;
    if (!c || !state || !bytes) return fmi2Error;
    if (size < sizeof(cd_data)) return cd_fail(c, "fmi2SerializeFMUstate: buffer too small");
    memcpy(bytes, state, sizeof(cd_data));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte bytes[], size_t size,
                                   fmi2FMUstate *state)
{
    cd_instance *c = (cd_instance *)comp;
    if (!c || !bytes || !state) return fmi2Error;
    if (size != sizeof(cd_data)) return cd_fail(c, "fmi2DeSerializeFMUstate: wrong size");
    if (!*state) {
        *state = c->alloc(1, sizeof(cd_data));
        if (!*state) return cd_fail(c, "fmi2DeSerializeFMUstate: out of memory");
    }
    memcpy(*state, bytes, sizeof(cd_data));
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference vUnknown[],
                                        size_t nUnknown, const fmi2ValueReference vKnown[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    (void)vUnknown;
    (void)nUnknown;
    (void)vKnown;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    if (!comp) return fmi2Error;
    return cd_fail((cd_instance *)comp, "directional derivatives are not provided");
}

/* ---------------------------------------------------------------- Model Exchange */
#ifndef CD_CONTROLLER_ONLY

fmi2Status fmi2EnterEventMode(fmi2Component comp)
{
    cd_instance *c = (cd_instance *)comp;
    if (!c) return fmi2Error;
    if (c->d.phase != PH_CONTINUOUS && c->d.phase != PH_EVENT)
        return cd_fail(c, "fmi2EnterEventMode: not in continuous-time mode");
    c->d.phase = PH_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component comp, fmi2EventInfo *info)
{
    cd_instance *c = (cd_instance *)comp;
    if (!c || !info) return fmi2Error;
    if (c->d.phase != PH_EVENT) return cd_fail(c, "fmi2NewDiscreteStates: not in event mode");
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
#ifdef CD_CLOSED_LOOP
    if (cd_sample_due(c, c->d.time)) {
        if (cd_controller(c, 1)) return cd_fail(c, "controller evaluation failed");
    }
    info->nextEventTimeDefined = fmi2True;
    info->nextEventTime = cd_next_sample(c);
#else
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
#endif
#ifdef CD_NZ
    {
        int reset;
        if (cd_update_modes(c, 0, &reset)) return cd_fail(c, "switch evaluation failed");
        if (reset) info->valuesOfContinuousStatesChanged = fmi2True;
    }
#endif
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component comp)
{
    cd_instance *c = (cd_instance *)comp;
    if (!c) return fmi2Error;
    if (c->d.phase != PH_EVENT) return cd_fail(c, "fmi2EnterContinuousTimeMode: not in event mode");
    c->d.phase = PH_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component comp,
                                       fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!comp || !enterEventMode || !terminateSimulation) return fmi2Error;
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component comp, fmi2Real time)
{
    cd_instance *c = (cd_instance *)comp;
    if (!c) return fmi2Error;
    c->d.time = time;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component comp, const fmi2Real x[], size_t nx)
{
    cd_instance *c = (cd_instance *)comp;
    size_t i;
    if (!c) return fmi2Error;
    if (nx != CD_NX || !x) return cd_fail(c, "fmi2SetContinuousStates: wrong number of states");
    for (i = 0; i < nx; ++i) c->d.r[CD_X + i] = x[i];
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component comp, fmi2Real derivatives[], size_t nx)
{
    cd_instance *c = (cd_instance *)comp;
    size_t i;
    if (!c) return fmi2Error;
    if (nx != CD_NX || !derivatives) return cd_fail(c, "fmi2GetDerivatives: wrong size");
    if (cd_ode(c, c->d.r + CD_X, c->tmp)) return cd_fail(c, "ode evaluation failed");
    for (i = 0; i < nx; ++i) {
        if (!isfinite(c->tmp[i])) return cd_fail(c, "fmi2GetDerivatives: derivative not finite");
        derivatives[i] = c->tmp[i];
    }
    return fmi2OK;
}

#ifdef CD_NZ
fmi2Status fmi2GetEventIndicators(fmi2Component comp, fmi2Real eventIndicators[], size_t ni)
{
    cd_instance *c = (cd_instance *)comp;
    double g[CD_NZ], a[CD_NZ], b[CD_NZ];
    size_t k;
    if (!c) return fmi2Error;
    if (ni != CD_NZ || !eventIndicators) return cd_fail(c, "fmi2GetEventIndicators: wrong size");
    if (cd_switching(c, g, a, b)) return cd_fail(c, "switch evaluation failed");
    for (k = 0; k < ni; ++k) {
        double z = (cd_switch_kind[k] == 0 && c->d.mode[k] == 0.0) ? -b[k] - fabs(a[k]) : g[k];
        if (!isfinite(z)) return cd_fail(c, "fmi2GetEventIndicators: indicator not finite");
        eventIndicators[k] = z;
    }
    return fmi2OK;
}
#else
fmi2Status fmi2GetEventIndicators(fmi2Component comp, fmi2Real eventIndicators[], size_t ni)
{
    (void)eventIndicators;
    if (!comp) return fmi2Error;
    return ni == 0 ? fmi2OK : cd_fail((cd_instance *)comp, "the FMU has no event indicators");
}
#endif

fmi2Status fmi2GetContinuousStates(fmi2Component comp, fmi2Real x[], size_t nx)
{
    cd_instance *c = (cd_instance *)comp;
    size_t i;
    if (!c) return fmi2Error;
    if (nx != CD_NX || !x) return cd_fail(c, "fmi2GetContinuousStates: wrong number of states");
    for (i = 0; i < nx; ++i) x[i] = c->d.r[CD_X + i];
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component comp, fmi2Real x_nominal[], size_t nx)
{
    cd_instance *c = (cd_instance *)comp;
    size_t i;
    if (!c) return fmi2Error;
    if (nx != CD_NX || !x_nominal) return cd_fail(c, "fmi2GetNominalsOfContinuousStates: wrong size");
    for (i = 0; i < nx; ++i) x_nominal[i] = cd_nominal[i];
    return fmi2OK;
}

#endif /* CD_CONTROLLER_ONLY */

/* ---------------------------------------------------------------- Co-Simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    (void)vr;
    (void)order;
    (void)value;
    if (!comp) return fmi2Error;
    return nvr == 0 ? fmi2OK
                    : cd_fail((cd_instance *)comp, "the FMU holds its inputs (canInterpolateInputs=false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[])
{
    (void)vr;
    (void)order;
    (void)value;
    if (!comp) return fmi2Error;
    return nvr == 0 ? fmi2OK
                    : cd_fail((cd_instance *)comp, "output derivatives are not provided (maxOutputDerivativeOrder=0)");
}

#ifndef CD_CONTROLLER_ONLY
/* integrate r[CD_X] over dt in equal RK4 substeps no longer than r[CD_HMAX] */
static fmi2Status cd_integrate(cd_instance *c, double dt)
{
    double hmax = c->d.r[CD_HMAX];
    long n, i;
    int rc;
    if (!(dt > 0.0)) return fmi2OK;
    n = (long)ceil(dt / hmax - 1e-9);
    if (n < 1) n = 1;
    for (i = 0; i < n; ++i) {
        rc = cd_rk4(c, dt / (double)n);
        if (rc == 1) return cd_fail(c, "plant step evaluation failed");
        if (rc == 2) return cd_fail(c, "fmi2DoStep: the state is no longer finite");
    }
    return fmi2OK;
}
#else
/* a communication step of n Ts (n >= 0 whole, to within CD_STEP_RTOL of Ts): n controller
   samples on the held inputs; with fault_reset true, the fault reset comes first */
static fmi2Status cd_controller_steps(cd_instance *c, double h)
{
    double ratio = h / CD_TS;
    double n = floor(ratio + 0.5);
    long k;
    if (fabs(ratio - n) > CD_STEP_RTOL) {
        char msg[200];
        snprintf(msg, sizeof msg,
                 "fmi2DoStep: communication step %.17g s is not a whole multiple of the "
                 "controller's sample time Ts = %.17g s (controller.Ts)", h, CD_TS);
        return cd_fail(c, msg);
    }
    if (c->d.fault_reset) CD_API(fault_reset)(&c->d.ctl);
    for (k = 0; k < (long)n; ++k) {
        if (cd_sample(c)) return cd_fail(c, "controller evaluation failed");
    }
    return fmi2OK;
}
#endif

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentCommunicationPoint)
{
    cd_instance *c = (cd_instance *)comp;
    double t_end;
    fmi2Status status;
    (void)noSetFMUStatePriorToCurrentCommunicationPoint;
    if (!c) return fmi2Error;
    if (c->d.phase != PH_STEP) return cd_fail(c, "fmi2DoStep: not initialized");
    if (!(communicationStepSize >= 0.0))
        return cd_fail(c, "fmi2DoStep: negative communication step size");
    c->d.time = currentCommunicationPoint;
    t_end = currentCommunicationPoint + communicationStepSize;
#ifdef CD_CLOSED_LOOP
    /* samples at the step's start and inside it use the inputs held over the step; one at
       the step's end (within 1e-9 Ts) is taken by the next fmi2DoStep, after the host has set
       the inputs for that instant */
    if (cd_sample_due(c, c->d.time)) {
        if (cd_controller(c, 1)) return cd_fail(c, "controller evaluation failed");
    }
    while (t_end - c->d.time > 1e-9 * CD_TS) {
        double t_seg;
        if (cd_sample_due(c, c->d.time)) {
            if (cd_controller(c, 1)) return cd_fail(c, "controller evaluation failed");
        }
        t_seg = cd_next_sample(c);
        if (t_seg > t_end) t_seg = t_end;
        if (!(t_seg > c->d.time)) return cd_fail(c, "fmi2DoStep: controller sampling stalled");
        status = cd_integrate(c, t_seg - c->d.time);
        if (status != fmi2OK) return status;
        c->d.time = t_seg;
    }
#elif defined(CD_CONTROLLER_ONLY)
    status = cd_controller_steps(c, communicationStepSize);
    if (status != fmi2OK) return status;
#else
    status = cd_integrate(c, communicationStepSize);
    if (status != fmi2OK) return status;
#endif
    c->d.time = t_end;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component comp)
{
    if (!comp) return fmi2Error;
    return cd_fail((cd_instance *)comp, "fmi2CancelStep: fmi2DoStep never runs asynchronously");
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s;
    if (!comp || !value) return fmi2Error;
    *value = fmi2OK;
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value)
{
    cd_instance *c = (cd_instance *)comp;
    if (!c || !value) return fmi2Error;
    if (s == fmi2LastSuccessfulTime) {
        *value = c->d.time;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s;
    (void)value;
    return comp ? fmi2Discard : fmi2Error;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value)
{
    (void)s;
    if (!comp || !value) return fmi2Error;
    *value = fmi2False;
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value)
{
    (void)s;
    (void)value;
    return comp ? fmi2Discard : fmi2Error;
}
