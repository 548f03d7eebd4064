/* @NAME@: a maglev-rt controller of the MB motor in C (written by `maglev new
 * controller`): velocity feedback to the active radial damper; gain, cut-off,
 * planes and force limit from the run config's [controller] table. `make`
 * builds it against @ROOT@/target/release/libmaglev_c.so. */
#include <math.h>
#include <stdio.h>

#include "maglev_controller.h"

typedef struct {
    double gain, cutoff_hz, plane_m, probe_offset_m, limit, dt, last[2], velocity[2];
    int primed;
} law;

static int setup(void *user, const maglev_setup *s) {
    law *l = (law *)user;
    const maglev_config *c = s->config;
    if (maglev_config_f64(c, "controller.gain_n_s_m", &l->gain) ||
        maglev_config_f64(c, "controller.cutoff_hz", &l->cutoff_hz) ||
        maglev_config_f64(c, "controller.actuator_offset_m", &l->plane_m) ||
        maglev_config_f64(c, "controller.probe_offset_m", &l->probe_offset_m) ||
        maglev_config_f64(c, "controller.force_limit_n", &l->limit)) {
        fprintf(stderr, "@NAME@: a controller of the mb-motor machine, the run's is %s\n", s->machine);
        return 11;
    }
    l->dt = s->period_s;
    return MAGLEV_OK;
}

static int step(void *user, const maglev_MbSensorFrame *f, maglev_MbDamperCommand *cmd) {
    law *l = (law *)user;
    const double *p = f->probes_m;
    double wu = (l->plane_m + l->probe_offset_m) / (2.0 * l->probe_offset_m);
    double x[2] = {wu * p[0] + (1.0 - wu) * p[2], wu * p[1] + (1.0 - wu) * p[3]};
    double alpha = 1.0 - exp(-6.283185307179586 * l->cutoff_hz * l->dt);
    for (int i = 0; i < 2; i++) {
        if (l->primed) l->velocity[i] += alpha * ((x[i] - l->last[i]) / l->dt - l->velocity[i]);
        l->last[i] = x[i];
    }
    l->primed = 1;
    double fx = -l->gain * l->velocity[0], fy = -l->gain * l->velocity[1];
    double mag = hypot(fx, fy);
    cmd->controller_id = 1;
    if (mag > l->limit) {
        fx *= l->limit / mag;
        fy *= l->limit / mag;
        cmd->status = MAGLEV_STATUS_SATURATED;
    }
    cmd->damper_force_n[0] = fx;
    cmd->damper_force_n[1] = fy;
    return MAGLEV_OK;
}

static void reset(void *user) {
    law *l = (law *)user;
    l->primed = 0;
    l->velocity[0] = l->velocity[1] = 0.0;
}

int main(int argc, char **argv) {
    static law state;
    maglev_mb_controller c = {MAGLEV_CONTRACT_VERSION, "@NAME@", &state, setup, step, reset, NULL};
    return maglev_serve_mb(&c, argc, argv);
}
