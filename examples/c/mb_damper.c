/* A C controller of the second machine, the passive magnetic-bearing motor:
 * velocity feedback to the active radial damper, a port of the built-in
 * controller (maglev_controller::mb). The rotor axis at the actuator plane is
 * interpolated between the two probe planes, differentiated at the control
 * rate, low-passed (first order), and the force is -gain * velocity, scaled
 * down to the force limit. Gain, cut-off, planes and limit come from the run
 * config's [controller] table (the built-in defaults filled in).
 *
 *     cc -std=c99 -O2 -ffp-contract=off -I sdk/c examples/c/mb_damper.c \
 *        -L target/release -lmaglev_c -Wl,-rpath,$PWD/target/release -lm -o target/c-mb-damper
 *     maglev run --config deploy/mb-motor.toml --controller-cmd target/c-mb-damper
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "maglev_controller.h"

typedef struct {
    double gain, cutoff_hz, plane_m, probe_offset_m, force_limit_n, dt;
    double last[2], velocity[2];
    int primed;
} damper;

static int setup(void *user, const maglev_setup *s) {
    damper *d = (damper *)user;
    if (strcmp(s->machine, "mb-motor") != 0) {
        fprintf(stderr, "mb_damper.c: a controller of the mb-motor machine, the run's is %s\n", s->machine);
        return 10;
    }
    if (maglev_config_f64(s->config, "controller.gain_n_s_m", &d->gain) ||
        maglev_config_f64(s->config, "controller.cutoff_hz", &d->cutoff_hz) ||
        maglev_config_f64(s->config, "controller.actuator_offset_m", &d->plane_m) ||
        maglev_config_f64(s->config, "controller.probe_offset_m", &d->probe_offset_m) ||
        maglev_config_f64(s->config, "controller.force_limit_n", &d->force_limit_n)) {
        fprintf(stderr, "mb_damper.c: the [controller] table lacks a key\n");
        return 11;
    }
    d->dt = 1.0 / s->rate_hz;
    return MAGLEV_OK;
}

static int step(void *user, const maglev_MbSensorFrame *f, maglev_MbDamperCommand *cmd) {
    damper *d = (damper *)user;
    const double *p = f->probes_m;
    cmd->controller_id = 1;
    if (!(isfinite(p[0]) && isfinite(p[1]) && isfinite(p[2]) && isfinite(p[3]))) {
        cmd->status = MAGLEV_STATUS_BAD_INPUT | MAGLEV_STATUS_SAFE_STATE; /* zero force */
        return MAGLEV_OK;
    }
    double ls = d->probe_offset_m;
    double wu = (d->plane_m + ls) / (2.0 * ls);
    double wl = 1.0 - wu;
    double x[2] = {wu * p[0] + wl * p[2], wu * p[1] + wl * p[3]};
    double force[2] = {0.0, 0.0};
    if (!d->primed) {
        /* The first frame only sets the position. */
        d->primed = 1;
    } else {
        double alpha = 1.0 - exp(-6.283185307179586 * d->cutoff_hz * d->dt);
        for (int i = 0; i < 2; i++) {
            double raw = (x[i] - d->last[i]) / d->dt;
            d->velocity[i] += alpha * (raw - d->velocity[i]);
        }
        force[0] = -d->gain * d->velocity[0];
        force[1] = -d->gain * d->velocity[1];
    }
    d->last[0] = x[0];
    d->last[1] = x[1];
    double mag = hypot(force[0], force[1]);
    double k = 1.0;
    if (mag > d->force_limit_n) {
        cmd->status |= MAGLEV_STATUS_SATURATED;
        k = d->force_limit_n / mag;
    }
    cmd->damper_force_n[0] = force[0] * k;
    cmd->damper_force_n[1] = force[1] * k;
    return MAGLEV_OK;
}

static void reset(void *user) {
    damper *d = (damper *)user;
    d->last[0] = d->last[1] = d->velocity[0] = d->velocity[1] = 0.0;
    d->primed = 0;
}

int main(int argc, char **argv) {
    static damper d;
    maglev_mb_controller c = {MAGLEV_CONTRACT_VERSION, "c mb damper", &d, setup, step, reset, NULL};
    return maglev_serve_mb(&c, argc, argv);
}
