/* A C controller that misbehaves as MAGLEV_C_FAULT says, for the tests of the
 * C ABI runner's errors (tests/e2e/c_abi.rs). Until its fault it is a PD law
 * with gravity feed-forward that holds the rotor up.
 *
 *   step:<tick>:<code>  the step callback returns <code> from frame <tick> on
 *   setup:<code>        the setup callback returns <code>
 *   version:<n>         built as if against contract version <n>
 *   nostep              no step callback
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "maglev_controller.h"

typedef struct {
    const maglev_cone *cone;
    double weight, last[5], dt;
    int primed, setup_code, step_code;
    unsigned long long step_from;
} faulty;

static int setup(void *user, const maglev_setup *s) {
    faulty *c = (faulty *)user;
    if (c->setup_code != 0) return c->setup_code;
    double mass;
    if (s->cone == NULL || maglev_config_f64(s->config, "controller.nominal.rotor.mass_kg", &mass)) return 10;
    c->cone = s->cone;
    c->weight = mass * s->gravity_m_s2;
    c->dt = s->period_s;
    return MAGLEV_OK;
}

static int step(void *user, const maglev_SensorFrame *f, maglev_ActuatorCommand *cmd) {
    static const double kp[5] = {160000.0, 160000.0, 160000.0, 25000.0, 25000.0};
    static const double kd[5] = {3000.0, 3000.0, 3000.0, 400.0, 400.0};
    faulty *c = (faulty *)user;
    if (c->step_code != 0 && f->tick >= c->step_from) return c->step_code;
    double pose[5], w[5];
    maglev_cone_pose(c->cone, f, pose);
    if (!c->primed) memcpy(c->last, pose, sizeof pose);
    c->primed = 1;
    for (int i = 0; i < 5; i++) {
        w[i] = -kp[i] * pose[i] - kd[i] * (pose[i] - c->last[i]) / c->dt;
        c->last[i] = pose[i];
    }
    w[2] += c->weight;
    return maglev_cone_currents(c->cone, w, cmd);
}

int main(int argc, char **argv) {
    static faulty state;
    maglev_controller c = {MAGLEV_CONTRACT_VERSION, "c faulty", &state, setup, step, NULL, NULL};
    const char *fault = getenv("MAGLEV_C_FAULT");
    unsigned long long n = 0;
    int code = 0;
    if (fault == NULL) {
    } else if (sscanf(fault, "step:%llu:%d", &n, &code) == 2) {
        state.step_from = n;
        state.step_code = code;
    } else if (sscanf(fault, "setup:%d", &code) == 1) {
        state.setup_code = code;
    } else if (sscanf(fault, "version:%llu", &n) == 1) {
        c.contract_version = n;
    } else if (strcmp(fault, "nostep") == 0) {
        c.step = NULL;
    } else {
        fprintf(stderr, "faulty.c: MAGLEV_C_FAULT=%s is none of step:T:C, setup:C, version:N, nostep\n", fault);
        return 2;
    }
    return maglev_serve(&c, argc, argv);
}
