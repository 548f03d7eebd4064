/* The thesis PID controller in C, through the C ABI runner (libmaglev_c).
 *
 * A port of the built-in PidController (services/controller/src/{lib,pid}.rs):
 * five PIDs (x, y, z, theta_x, theta_y) with a first-order filtered derivative,
 * clamping anti-windup and output saturation, gravity feed-forward on Fz,
 * gyroscopic compensation (thesis Eq. 14) from filtered tilt rates, then the
 * library's maglev_cone_currents (allocation, axial gain, thermal limit).
 * Gains, limits and the reference come from the run config's [controller]
 * table through maglev_config_f64, which fills in the built-in defaults.
 *
 * Every floating-point operation is the Rust code's, in the same order, so a
 * lockstep run is bit-exact with the built-in controller's when compiled
 * without contraction into fused multiply-adds (this CPU has FMA):
 *
 *     cargo build --release -p maglev-c
 *     cc -std=c99 -O2 -ffp-contract=off -I sdk/c examples/c/pid.c \
 *        -L target/release -lmaglev_c -Wl,-rpath,$PWD/target/release -lm -o target/c-pid
 *     maglev run --mode lockstep --duration 0.5 --controller-cmd target/c-pid
 */
#include <math.h>
#include <stdio.h>

#include "maglev_controller.h"

/* One axis: u = KP e + integral(KI e) + KD de/dt, the derivative low-passed,
 * the output clamped to +-limit. */
typedef struct {
    double kp, ki, kd, dt, limit, alpha;
    double integral, prev_error, derivative;
    int primed;
} pid_axis;

static double clamp(double x, double lo, double hi) {
    /* f64::clamp: NaN stays NaN. */
    if (x < lo) x = lo;
    if (x > hi) x = hi;
    return x;
}

static double signum(double x) {
    /* f64::signum: NaN stays NaN, -0.0 is -1. */
    return isnan(x) ? x : copysign(1.0, x);
}

static void pid_init(pid_axis *p, const double g[3], double dt, double filter_hz, double limit) {
    p->kp = g[0];
    p->ki = g[1];
    p->kd = g[2];
    p->dt = dt;
    p->limit = limit;
    if (filter_hz > 0.0) {
        double tau = 1.0 / (6.283185307179586 * filter_hz);
        p->alpha = dt / (tau + dt);
    } else {
        p->alpha = 1.0;
    }
    p->integral = p->prev_error = p->derivative = 0.0;
    p->primed = 0;
}

static void pid_reset(pid_axis *p) {
    p->integral = p->prev_error = p->derivative = 0.0;
    p->primed = 0;
}

/* One sample: the saturated output; *saturated says whether it saturated. */
static double pid_update(pid_axis *p, double error, int *saturated) {
    if (!p->primed) {
        p->prev_error = error; /* no derivative kick on the first sample */
        p->primed = 1;
    }
    double raw = (error - p->prev_error) / p->dt;
    p->prev_error = error;
    p->derivative += p->alpha * (raw - p->derivative);
    double unsat = p->kp * error + p->integral + p->kd * p->derivative;
    double out = clamp(unsat, -p->limit, p->limit);
    *saturated = out != unsat;
    /* Clamping anti-windup: no integration while saturated in the error's direction. */
    if (!(*saturated && signum(unsat) == signum(error))) {
        p->integral = clamp(p->integral + p->ki * error * p->dt, -p->limit, p->limit);
    }
    return out;
}

/* Bumpless transfer: the integral that would have made the last output `output`. */
static void pid_align(pid_axis *p, double output) {
    double rest = p->kp * p->prev_error + p->kd * p->derivative;
    p->integral = clamp(output - rest, -p->limit, p->limit);
}

typedef struct {
    const maglev_cone *cone;
    pid_axis axes[5];
    pid_axis rate_x, rate_y; /* filtered differentiators of the measured tilts */
    double mass, iz, gravity, momentum;
    int gravity_feedforward, gyro_compensation, align_on_switch;
    uint64_t controller_id;
    maglev_ActuatorCommand last;
} pid_controller;

/* [controller] `key` (the built-in default when the file has none). */
static int get(const maglev_setup *s, const char *key, double *out) {
    int rc = maglev_config_f64(s->config, key, out);
    if (rc != MAGLEV_OK) fprintf(stderr, "pid.c: [controller] %s: error %d\n", key, rc);
    return rc;
}

static int get_bool(const maglev_setup *s, const char *key, int *out) {
    int rc = maglev_config_bool(s->config, key, out);
    if (rc != MAGLEV_OK) fprintf(stderr, "pid.c: [controller] %s: error %d\n", key, rc);
    return rc;
}

static int gains(const maglev_setup *s, const char *table, double g[3]) {
    static const char *const names[3] = {"kp", "ki", "kd"};
    char key[64];
    for (int i = 0; i < 3; i++) {
        snprintf(key, sizeof key, "controller.%s.%s", table, names[i]);
        if (get(s, key, &g[i]) != MAGLEV_OK) return 1;
    }
    return 0;
}

static int setup(void *user, const maglev_setup *s) {
    pid_controller *c = (pid_controller *)user;
    if (s->cone == NULL) {
        fprintf(stderr, "pid.c: a controller of the cone machine, the run's is %s\n", s->machine);
        return 10;
    }
    double pos[3], ori[3], filter_hz, force_limit, torque_limit, id;
    if (gains(s, "position", pos) || gains(s, "orientation", ori) ||
        get(s, "controller.derivative_filter_hz", &filter_hz) ||
        get(s, "controller.force_limit_n", &force_limit) ||
        get(s, "controller.torque_limit_nm", &torque_limit) ||
        get(s, "controller.nominal.rotor.mass_kg", &c->mass) ||
        get(s, "controller.nominal.rotor.inertia_kg_m2.2", &c->iz) ||
        get(s, "controller.controller_id", &id) ||
        get_bool(s, "controller.gravity_feedforward", &c->gravity_feedforward) ||
        get_bool(s, "controller.gyro_compensation", &c->gyro_compensation) ||
        get_bool(s, "controller.align_on_switch", &c->align_on_switch)) {
        return 11;
    }
    double dt = 1.0 / s->rate_hz;
    for (int i = 0; i < 3; i++) pid_init(&c->axes[i], pos, dt, filter_hz, force_limit);
    for (int i = 3; i < 5; i++) pid_init(&c->axes[i], ori, dt, filter_hz, torque_limit);
    static const double diff[3] = {0.0, 0.0, 1.0};
    pid_init(&c->rate_x, diff, dt, filter_hz, INFINITY);
    pid_init(&c->rate_y, diff, dt, filter_hz, INFINITY);
    c->cone = s->cone;
    c->gravity = s->gravity_m_s2;
    c->controller_id = (uint64_t)id;
    c->momentum = 0.0;
    return MAGLEV_OK;
}

static int finite_frame(const maglev_SensorFrame *f) {
    return isfinite(f->upper_x_m) && isfinite(f->upper_y_m) && isfinite(f->lower_x_m) &&
           isfinite(f->lower_y_m) && isfinite(f->axial_z_m) && isfinite(f->rotor_speed_rad_s);
}

static int step(void *user, const maglev_SensorFrame *f, maglev_ActuatorCommand *cmd) {
    pid_controller *c = (pid_controller *)user;
    if (!finite_frame(f)) {
        *cmd = c->last; /* hold the last command, and say why */
        cmd->status |= MAGLEV_STATUS_BAD_INPUT;
        return MAGLEV_OK;
    }
    double t = (double)f->sim_time_ns * 1e-9;
    double meas[5], ref[5], out[5];
    maglev_cone_pose(c->cone, f, meas);
    maglev_cone_reference(c->cone, t, ref);
    uint32_t flags = 0;
    for (int i = 0; i < 5; i++) {
        int sat;
        out[i] = pid_update(&c->axes[i], ref[i] - meas[i], &sat);
        if (sat) flags |= MAGLEV_STATUS_SATURATED;
    }
    int ignored;
    pid_update(&c->rate_x, meas[3], &ignored);
    pid_update(&c->rate_y, meas[4], &ignored);
    if (c->gravity_feedforward) out[2] += c->mass * c->gravity;
    c->momentum = f->rotor_speed_rad_s * c->iz;
    if (c->gyro_compensation) {
        /* Eq. 14: tau_x = Ix theta_x'' + wz Iz theta_y', tau_y = Iy theta_y'' - wz Iz theta_x'. */
        double h = c->momentum;
        out[3] += h * c->rate_y.derivative;
        out[4] -= h * c->rate_x.derivative;
    }
    cmd->controller_id = c->controller_id;
    cmd->status = flags;
    maglev_cone_currents(c->cone, out, cmd);
    c->last = *cmd;
    return MAGLEV_OK;
}

static int align(void *user, const maglev_ActuatorCommand *applied) {
    pid_controller *c = (pid_controller *)user;
    if (!c->align_on_switch) return 0;
    int same = applied->axial_imbalance_a == c->last.axial_imbalance_a;
    int finite = isfinite(applied->axial_imbalance_a);
    for (size_t i = 0; i < MAGLEV_LATERAL_CURRENTS; i++) {
        same = same && applied->control_currents_a[i] == c->last.control_currents_a[i];
        finite = finite && isfinite(applied->control_currents_a[i]);
    }
    if (same) return 1; /* aligned already */
    if (!finite) return 0;
    double w[5];
    maglev_cone_wrench(c->cone, applied, w);
    if (c->gravity_feedforward) w[2] -= c->mass * c->gravity;
    if (c->gyro_compensation) {
        w[3] -= c->momentum * c->rate_y.derivative;
        w[4] += c->momentum * c->rate_x.derivative;
    }
    for (int i = 0; i < 5; i++) pid_align(&c->axes[i], w[i]);
    return 1;
}

static void reset(void *user) {
    pid_controller *c = (pid_controller *)user;
    for (int i = 0; i < 5; i++) pid_reset(&c->axes[i]);
    pid_reset(&c->rate_x);
    pid_reset(&c->rate_y);
    c->momentum = 0.0;
    maglev_ActuatorCommand zero = {0};
    c->last = zero;
}

int main(int argc, char **argv) {
    static pid_controller pid;
    maglev_controller c = {MAGLEV_CONTRACT_VERSION, "c pid", &pid, setup, step, reset, align};
    return maglev_serve(&c, argc, argv);
}
