/* @NAME@: a maglev-rt controller of the cone machine in C (written by `maglev new
 * controller`): a PD law per axis in forces and torques with the rotor's weight
 * added to Fz; the C ABI runner's maglev_cone_currents turns the wrench into
 * currents. `make` builds it against @ROOT@/target/release/libmaglev_c.so. */
#include <math.h>
#include <stdio.h>

#include "maglev_controller.h"

/* Stiffness per axis (N/m, N m/rad) and damping (N s/m, N m s/rad). */
static const double kp[5] = {160000.0, 160000.0, 160000.0, 25000.0, 25000.0};
static const double kd[5] = {3000.0, 3000.0, 3000.0, 400.0, 400.0};
#define VELOCITY_FILTER_HZ 1000.0

typedef struct {
    const maglev_cone *cone;
    double dt, alpha, weight, previous[5], velocity[5];
    int primed;
} law;

static int setup(void *user, const maglev_setup *s) {
    law *l = (law *)user;
    double mass;
    if (s->cone == NULL) {
        fprintf(stderr, "@NAME@: a controller of the cone machine, the run's is %s\n", s->machine);
        return 10;
    }
    if (maglev_config_f64(s->config, "controller.nominal.rotor.mass_kg", &mass) != MAGLEV_OK) return 11;
    l->cone = s->cone;
    l->dt = s->period_s;
    l->alpha = l->dt / (l->dt + 1.0 / (6.283185307179586 * VELOCITY_FILTER_HZ));
    l->weight = mass * s->gravity_m_s2;
    return MAGLEV_OK;
}

static int step(void *user, const maglev_SensorFrame *f, maglev_ActuatorCommand *cmd) {
    law *l = (law *)user;
    double pose[5], wrench[5];
    maglev_cone_pose(l->cone, f, pose);
    for (int i = 0; i < 5; i++) {
        double previous = l->primed ? l->previous[i] : pose[i];
        l->velocity[i] += l->alpha * ((pose[i] - previous) / l->dt - l->velocity[i]);
        wrench[i] = -kp[i] * pose[i] - kd[i] * l->velocity[i];
        l->previous[i] = pose[i];
    }
    l->primed = 1;
    wrench[2] += l->weight;
    cmd->controller_id = 1;
    return maglev_cone_currents(l->cone, wrench, cmd);
}

static void reset(void *user) {
    law *l = (law *)user;
    l->primed = 0;
    for (int i = 0; i < 5; i++) l->velocity[i] = 0.0;
}

int main(int argc, char **argv) {
    static law state;
    maglev_controller c = {MAGLEV_CONTRACT_VERSION, "@NAME@", &state, setup, step, reset, NULL};
    return maglev_serve(&c, argc, argv);
}
