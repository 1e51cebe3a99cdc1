/* fmi2Functions.c - the hoist as an FMI 2.0 Co-Simulation slave (hand-written; hoist_ocp.export.fmu).
 *
 * State: the null-space state xi = (q_i, qd_i) of the exported model (hoist.h), the cable length l,
 * its speed v and the time t. Input: the rope's acceleration a (m/s^2), held over each
 * communication step, so l and v advance exactly: l(t + tau) = l + v tau + a tau^2 / 2. Each
 * communication step H is k internal steps of length H / k, k = H / step a whole number (refused
 * otherwise); each internal step is one fixed-step Radau IIA step of hoist_step_factor /
 * hoist_step_apply with MG, CG, KG frozen at the step's midpoint (the fixed path's freeze_steps = 1:
 * a slave sees its input only up to the end of the current communication step). The start is
 * rest in static equilibrium at l0. Outputs are evaluated when asked (hoist_signals).
 *
 * Real-time use: every buffer lives in the instance, allocated once by fmi2Instantiate through the
 * environment's allocateMemory; no allocation, no file I/O, no printf or exit afterwards. Errors go
 * through the environment's logger. Instances share no state. */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "fmi2Functions.h"
#include "hoist.h"
#include "hoist_fmu.h"

typedef enum { INSTANTIATED, INITIALIZATION, STEP, TERMINATED } mode;

typedef struct {
    fmi2CallbackFunctions cb;
    char name[128];
    mode state;
    int logging;
    double real[HOIST_FMU_N_REAL];   /* every Real variable, indexed by its value reference */
    int integer[HOIST_FMU_N_INTEGER];
    double xi[HOIST_N_XI], t, l, v;  /* the state */
    int outputs_valid, warned_step, warned_slack;
    hoist_excitation exc;
    char message[512];
    hoist_factor factor;
    hoist_work work;
} instance;

static fmi2Status log_status(instance *in, fmi2Status status, const char *category) {
    if (in->cb.logger != NULL && (in->logging || status >= fmi2Warning))
        in->cb.logger(in->cb.componentEnvironment, in->name, status, category, in->message);
    return status;
}

/* the message is formatted into the instance (no '%' reaches the logger's format) */
#define FAIL(in, ...) (snprintf((in)->message, sizeof (in)->message, __VA_ARGS__), \
                       log_status((in), fmi2Error, "logStatusError"))
#define WARN(in, ...) (snprintf((in)->message, sizeof (in)->message, __VA_ARGS__), \
                       log_status((in), fmi2Warning, "logStatusWarning"))

static void start_values(instance *in) {
    memcpy(in->real, HOIST_FMU_START, sizeof in->real);
    in->integer[HOIST_FMU_VR_excitation] = HOIST_FMU_START_EXCITATION;
}

static void rest_state(instance *in) {
    memset(in->xi, 0, sizeof in->xi);
    in->l = in->real[HOIST_FMU_VR_l0];
    in->v = 0.0;
    in->outputs_valid = 0;
    in->warned_step = 0;
    in->warned_slack = 0;
    in->exc.kind = in->integer[HOIST_FMU_VR_excitation];
    in->exc.amp = in->real[HOIST_FMU_VR_e_amp];
    in->exc.omega = in->real[HOIST_FMU_VR_e_omega];
    in->exc.diameter = in->real[HOIST_FMU_VR_sheave_diameter];
    in->exc.phase = in->real[HOIST_FMU_VR_sheave_phase];
    in->exc.l0 = in->real[HOIST_FMU_VR_l0];
}

/* Each parameter within its range (hoist_fmu.h, from hoist_ocp.params), then the rules between them. */
static fmi2Status check_parameters(instance *in) {
    const double *r = in->real;
    int i, kind = in->integer[HOIST_FMU_VR_excitation];
    for (i = 0; i < HOIST_FMU_N_PARAM; ++i) {
        double x = r[i];
        if (!isfinite(x)) return FAIL(in, "%s = %.17g: must be a finite number", HOIST_FMU_NAME[i], x);
        if ((HOIST_FMU_MIN_KIND[i] == 1 && !(x >= HOIST_FMU_MIN[i])) || (HOIST_FMU_MIN_KIND[i] == 2 && !(x > HOIST_FMU_MIN[i])))
            return FAIL(in, "%s = %.17g %s: must be %s %.17g", HOIST_FMU_NAME[i], x, HOIST_FMU_UNIT[i],
                        HOIST_FMU_MIN_KIND[i] == 2 ? ">" : ">=", HOIST_FMU_MIN[i]);
        if (HOIST_FMU_HAS_MAX[i] && !(x <= HOIST_FMU_MAX[i]))
            return FAIL(in, "%s = %.17g %s: must be <= %.17g", HOIST_FMU_NAME[i], x, HOIST_FMU_UNIT[i], HOIST_FMU_MAX[i]);
    }
    if (kind != HOIST_EXCITATION_FIXED && kind != HOIST_EXCITATION_SHEAVE)
        return FAIL(in, "excitation = %d: allowed values are 0 (fixed) and 1 (sheave)", kind);
    if (kind == HOIST_EXCITATION_SHEAVE && !(r[HOIST_FMU_VR_sheave_diameter] > 0.0))
        return FAIL(in, "sheave_diameter = %.17g m: must be > 0 for excitation = 1 (sheave)", r[HOIST_FMU_VR_sheave_diameter]);
    if (!(fabs(r[HOIST_FMU_VR_Q23]) < sqrt(r[HOIST_FMU_VR_Q1] * r[HOIST_FMU_VR_Q4])))
        return FAIL(in, "Q23 = %.17g N.m: need Q1*Q4 > Q23^2 (a positive definite coupled stiffness)", r[HOIST_FMU_VR_Q23]);
    if (!(r[HOIST_FMU_VR_l0] < r[HOIST_FMU_VR_L]))
        return FAIL(in, "l0 = %.17g m: must lie in (0, L) = (0, %.17g) m", r[HOIST_FMU_VR_l0], r[HOIST_FMU_VR_L]);
    if (!((r[HOIST_FMU_VR_m] + r[HOIST_FMU_VR_rho1] * r[HOIST_FMU_VR_l0]) * r[HOIST_FMU_VR_g] / r[HOIST_FMU_VR_Q1]
          <= HOIST_FMU_MAX_STATIC_STRAIN))
        return FAIL(in, "m, rho1, g, Q1: the static strain (m + rho1 l0) g / Q1 is above %g (the model is linear in "
                    "small strains)", HOIST_FMU_MAX_STATIC_STRAIN);
    return fmi2OK;
}

/* The drive (l, v, a, ed, edd) at time t with length l and speed v. */
static void drive_at(instance *in, double t, double l, double v, double *drive) {
    drive[0] = l;
    drive[1] = v;
    drive[2] = in->real[HOIST_FMU_VR_a];
    drive[3] = drive[4] = 0.0;
    hoist_excitation_eval(&in->exc, t, drive);  /* kind and diameter checked at initialisation */
}

static fmi2Status update_outputs(instance *in) {
    double drive[5];
    if (in->outputs_valid) return fmi2OK;
    if (in->state == INSTANTIATED || in->state == INITIALIZATION) rest_state(in);  /* the parameters as set */
    drive_at(in, in->t, in->l, in->v, drive);
    if (hoist_signals_eval(in->xi, drive, in->real, in->real + HOIST_FMU_VR_SIGNALS, &in->work))
        return FAIL(in, "hoist_signals failed at t = %.17g s", in->t);
    in->real[HOIST_FMU_VR_l] = in->l;
    in->real[HOIST_FMU_VR_v] = in->v;
    in->real[HOIST_FMU_VR_e] = hoist_excitation_displacement(&in->exc, in->t, drive);
    in->outputs_valid = 1;
    if (!in->warned_slack && in->real[HOIST_FMU_VR_min_rope_force] < 0.0) {
        in->warned_slack = 1;
        return WARN(in, "t = %.17g s: the rope force reaches %.6g N below zero: the linear rope pushes, a real rope "
                    "is slack there; the outputs are outside the model's validity from here", in->t,
                    in->real[HOIST_FMU_VR_min_rope_force]);
    }
    return fmi2OK;
}

/* The fastest motion the step must resolve at length l, speed v: the bucket's bounce (as
   hoist_ocp.simulation.radau.bounce_frequency) or the excitation (Hz). */
static double fastest_frequency(const instance *in, double l, double v) {
    const double *r = in->real;
    double fb = sqrt(r[HOIST_FMU_VR_Q1] / (l * (r[HOIST_FMU_VR_m] + r[HOIST_FMU_VR_rho1] * l / 3.0))) / HOIST_TWO_PI;
    double fe = in->exc.kind == HOIST_EXCITATION_FIXED ? in->exc.omega / HOIST_TWO_PI : fabs(v) / (0.5 * HOIST_TWO_PI * in->exc.diameter);
    return fb > fe ? fb : fe;
}

/* ---------------------------------------------------------------- common functions */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String categories[]) {
    instance *in = (instance *)c;
    (void)n; (void)categories;
    if (in == NULL) return fmi2Error;
    in->logging = loggingOn != fmi2False;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    instance *in;
    (void)fmuResourceLocation; (void)visible;
    if (functions == NULL || functions->allocateMemory == NULL || functions->freeMemory == NULL) return NULL;
    if (fmuType != fmi2CoSimulation || fmuGUID == NULL || strcmp(fmuGUID, HOIST_FMU_GUID) != 0) {
        if (functions->logger != NULL)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                              fmuType != fmi2CoSimulation ? "this FMU supports Co-Simulation only"
                                                          : "the GUID does not match this FMU's modelDescription.xml");
        return NULL;
    }
    in = (instance *)functions->allocateMemory(1, sizeof(instance));
    if (in == NULL) return NULL;
    memset(in, 0, sizeof *in);
    in->cb = *functions;
    snprintf(in->name, sizeof in->name, "%s", instanceName != NULL ? instanceName : "hoist");
    in->logging = loggingOn != fmi2False;
    in->state = INSTANTIATED;
    start_values(in);
    rest_state(in);
    return in;
}

void fmi2FreeInstance(fmi2Component c) {
    instance *in = (instance *)c;
    if (in != NULL) in->cb.freeMemory(in);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    instance *in = (instance *)c;
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    if (in == NULL) return fmi2Error;
    if (in->state != INSTANTIATED) return FAIL(in, "fmi2SetupExperiment: only after fmi2Instantiate or fmi2Reset");
    if (!isfinite(startTime)) return FAIL(in, "startTime = %.17g s: must be finite", startTime);
    in->t = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    instance *in = (instance *)c;
    if (in == NULL) return fmi2Error;
    if (in->state != INSTANTIATED) return FAIL(in, "fmi2EnterInitializationMode: only after fmi2Instantiate or fmi2Reset");
    in->state = INITIALIZATION;
    in->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    instance *in = (instance *)c;
    if (in == NULL) return fmi2Error;
    if (in->state != INITIALIZATION) return FAIL(in, "fmi2ExitInitializationMode: not in initialization mode");
    if (check_parameters(in) != fmi2OK) return fmi2Error;
    rest_state(in);
    in->state = STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    instance *in = (instance *)c;
    if (in == NULL) return fmi2Error;
    in->state = TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    instance *in = (instance *)c;
    if (in == NULL) return fmi2Error;
    in->state = INSTANTIATED;
    in->t = 0.0;
    start_values(in);
    rest_state(in);
    return fmi2OK;
}

/* ---------------------------------------------------------------- getters and setters */
static fmi2Status check_refs(instance *in, const fmi2ValueReference vr[], size_t nvr, unsigned limit, const char *what) {
    size_t i;
    if (in == NULL) return fmi2Error;
    if (nvr > 0 && vr == NULL) return FAIL(in, "%s: no value references", what);
    for (i = 0; i < nvr; ++i)
        if (vr[i] >= limit) return FAIL(in, "%s: unknown value reference %u", what, (unsigned)vr[i]);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    instance *in = (instance *)c;
    size_t i;
    fmi2Status status = fmi2OK;
    if (in == NULL) return fmi2Error;
    if (check_refs(in, vr, nvr, HOIST_FMU_N_REAL, "fmi2GetReal") != fmi2OK) return fmi2Error;
    for (i = 0; i < nvr; ++i)
        if (vr[i] >= HOIST_FMU_VR_l) {
            status = update_outputs(in);
            if (status > fmi2Warning) return status;
            break;
        }
    for (i = 0; i < nvr; ++i) value[i] = in->real[vr[i]];
    return status;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    instance *in = (instance *)c;
    size_t i;
    if (in == NULL) return fmi2Error;
    if (check_refs(in, vr, nvr, HOIST_FMU_N_REAL, "fmi2SetReal") != fmi2OK) return fmi2Error;
    for (i = 0; i < nvr; ++i) {
        if (vr[i] > HOIST_FMU_VR_a)
            return FAIL(in, "fmi2SetReal: %s is an output", HOIST_FMU_NAME[vr[i]]);
        if (vr[i] < HOIST_FMU_VR_a && in->state != INSTANTIATED && in->state != INITIALIZATION)
            return FAIL(in, "fmi2SetReal: %s is a fixed parameter (set it before fmi2ExitInitializationMode)",
                        HOIST_FMU_NAME[vr[i]]);
        if (vr[i] == HOIST_FMU_VR_a && !isfinite(value[i]))
            return FAIL(in, "a = %.17g m/s^2: must be finite", value[i]);
    }
    for (i = 0; i < nvr; ++i) in->real[vr[i]] = value[i];
    in->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    instance *in = (instance *)c;
    size_t i;
    if (in == NULL) return fmi2Error;
    if (check_refs(in, vr, nvr, HOIST_FMU_N_INTEGER, "fmi2GetInteger") != fmi2OK) return fmi2Error;
    for (i = 0; i < nvr; ++i) value[i] = in->integer[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    instance *in = (instance *)c;
    size_t i;
    if (in == NULL) return fmi2Error;
    if (check_refs(in, vr, nvr, HOIST_FMU_N_INTEGER, "fmi2SetInteger") != fmi2OK) return fmi2Error;
    if (nvr > 0 && in->state != INSTANTIATED && in->state != INITIALIZATION)
        return FAIL(in, "fmi2SetInteger: excitation is a fixed parameter (set it before fmi2ExitInitializationMode)");
    for (i = 0; i < nvr; ++i) in->integer[vr[i]] = value[i];
    in->outputs_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    (void)value;
    return nvr == 0 ? fmi2OK : check_refs((instance *)c, vr, nvr, 0, "fmi2GetBoolean");
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    (void)value;
    return nvr == 0 ? fmi2OK : check_refs((instance *)c, vr, nvr, 0, "fmi2SetBoolean");
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    (void)value;
    return nvr == 0 ? fmi2OK : check_refs((instance *)c, vr, nvr, 0, "fmi2GetString");
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    (void)value;
    return nvr == 0 ? fmi2OK : check_refs((instance *)c, vr, nvr, 0, "fmi2SetString");
}

/* ---------------------------------------------------------------- not supported (capability flags false) */
static fmi2Status unsupported(fmi2Component c, const char *what) {
    instance *in = (instance *)c;
    if (in == NULL) return fmi2Error;
    snprintf(in->message, sizeof in->message, "%s is not supported by this FMU (see modelDescription.xml)", what);
    if (in->cb.logger != NULL) in->cb.logger(in->cb.componentEnvironment, in->name, fmi2Error, "logStatusError", in->message);
    return fmi2Error;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsupported(c, "fmi2GetFMUstate"); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)s; return unsupported(c, "fmi2SetFMUstate"); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsupported(c, "fmi2FreeFMUstate"); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    (void)s; (void)size;
    return unsupported(c, "fmi2SerializedFMUstateSize");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[], size_t size) {
    (void)s; (void)bytes; (void)size;
    return unsupported(c, "fmi2SerializeFMUstate");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *s) {
    (void)bytes; (void)size; (void)s;
    return unsupported(c, "fmi2DeSerializeFMUstate");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vu[], size_t nu,
                                        const fmi2ValueReference vk[], size_t nk, const fmi2Real dvk[], fmi2Real dvu[]) {
    (void)vu; (void)nu; (void)vk; (void)nk; (void)dvk; (void)dvu;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}
fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep"); }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetStatus");
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetIntegerStatus");
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetBooleanStatus");
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s; (void)value;
    return unsupported(c, "fmi2GetStringStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    instance *in = (instance *)c;
    if (in == NULL || value == NULL) return fmi2Error;
    if (s != fmi2LastSuccessfulTime) return unsupported(c, "fmi2GetRealStatus other than fmi2LastSuccessfulTime");
    *value = in->t;
    return fmi2OK;
}

/* ---------------------------------------------------------------- the step */
/* k internal steps of h = H / k over [t, t + H] with the acceleration a held: the drive is exact. */
static fmi2Status advance(instance *in, double t0, double H, long k) {
    double h = H / (double)k, l0 = in->l, v0 = in->v, a = in->real[HOIST_FMU_VR_a];
    double mid[5], drive3[15], next[HOIST_N_XI], tau;
    long j;
    int i, status;
    for (j = 0; j < k; ++j) {
        tau = ((double)j + 0.5) * h;
        drive_at(in, t0 + tau, l0 + v0 * tau + 0.5 * a * tau * tau, v0 + a * tau, mid);
        for (i = 0; i < 3; ++i) {
            tau = ((double)j + HOIST_RADAU_C[i]) * h;
            drive_at(in, t0 + tau, l0 + v0 * tau + 0.5 * a * tau * tau, v0 + a * tau, drive3 + 5 * i);
        }
        status = hoist_step_factor(&h, mid, in->real, &in->factor, &in->work);
        if (status == 0) status = hoist_step_apply(&in->factor, in->xi, drive3, in->real, next, &in->work);
        if (status) return FAIL(in, "the step's stage matrix is singular at t = %.17g s", t0 + (double)j * h);
        for (i = 0; i < HOIST_N_XI; ++i) {
            if (!isfinite(next[i])) return FAIL(in, "the state is not finite at t = %.17g s", t0 + ((double)j + 1.0) * h);
            in->xi[i] = next[i];
        }
    }
    in->l = l0 + v0 * H + 0.5 * a * H * H;
    in->v = v0 + a * H;
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real H, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    instance *in = (instance *)c;
    const double *r;
    double step, a, ratio, lmin, lmax;
    long k;
    fmi2Status status = fmi2OK;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (in == NULL) return fmi2Error;
    r = in->real;
    if (in->state != STEP) return FAIL(in, "fmi2DoStep: only after fmi2ExitInitializationMode (and before fmi2Terminate)");
    step = r[HOIST_FMU_VR_step];
    a = r[HOIST_FMU_VR_a];
    if (!(H > 0.0) || !isfinite(H)) return FAIL(in, "communicationStepSize = %.17g s: must be > 0", H);
    if (fabs(t - in->t) > 1e-9 * (fabs(in->t) > 1.0 ? fabs(in->t) : 1.0))
        return FAIL(in, "currentCommunicationPoint = %.17g s: the FMU is at t = %.17g s (it cannot go back)", t, in->t);
    ratio = H / step;
    k = (long)floor(ratio + 0.5);
    if (k < 1 || fabs((double)k * step - H) > 1e-9 * H)
        return FAIL(in, "communicationStepSize = %.17g s is not a whole multiple of the internal step step = %.17g s", H, step);
    if (k > HOIST_FMU_MAX_SUBSTEPS)
        return FAIL(in, "communicationStepSize = %.17g s: more than %d internal steps of %.17g s", H, HOIST_FMU_MAX_SUBSTEPS, step);
    if (!(fabs(a) < r[HOIST_FMU_VR_g]))
        return FAIL(in, "a = %.17g m/s^2: |a| must be below g = %.17g m/s^2 (faster is free fall: the rope goes slack, "
                    "outside the model)", a, r[HOIST_FMU_VR_g]);
    /* l is quadratic over the step: its extremes are at the ends or where v + a tau = 0 */
    lmin = lmax = in->l;
    {
        double ends[2], tau = a != 0.0 ? -in->v / a : -1.0;
        int i;
        ends[0] = in->l + in->v * H + 0.5 * a * H * H;
        ends[1] = tau > 0.0 && tau < H ? in->l + in->v * tau + 0.5 * a * tau * tau : in->l;
        for (i = 0; i < 2; ++i) {
            lmin = ends[i] < lmin ? ends[i] : lmin;
            lmax = ends[i] > lmax ? ends[i] : lmax;
        }
    }
    if (!(lmin > 0.0) || !(lmax < r[HOIST_FMU_VR_L]))
        return FAIL(in, "a = %.17g m/s^2 over [%.17g, %.17g] s takes the cable length out of (0, L) = (0, %.17g) m",
                    a, t, t + H, r[HOIST_FMU_VR_L]);
    if (!in->warned_step && H / (double)k > 1.0 / (HOIST_FMU_STEPS_PER_PERIOD * fastest_frequency(in, lmin, fabs(in->v) + fabs(a) * H))) {
        in->warned_step = 1;
        status = WARN(in, "step = %.17g s resolves the fastest motion at t = %.17g s (%.4g Hz) by fewer than %d steps per "
                      "period: the answer loses accuracy (a smaller step)", H / (double)k, t,
                      fastest_frequency(in, lmin, fabs(in->v) + fabs(a) * H), (int)HOIST_FMU_STEPS_PER_PERIOD);
    }
    if (advance(in, t, H, k) != fmi2OK) return fmi2Error;
    in->t = t + H;
    in->outputs_valid = 0;
    return status;
}
