// The smallest C++ controller that levitates the rotor (examples/python/hover.py
// in C++): a PD law per axis in forces and torques, the rotor's weight added to
// Fz, turned into currents by the library's maglev_cone_currents. The velocities
// are first-order filtered differences of the pose. No integral action: a
// constant load leaves an offset of load / KP.
//
//     cargo build --release -p maglev-c
//     c++ -std=c++17 -O2 -I sdk/c examples/cpp/hover.cpp -L target/release -lmaglev_c
//         -Wl,-rpath,$PWD/target/release -o target/cpp-hover     (one line)
//     maglev run --duration 0.5 --controller-cmd target/cpp-hover
#include <array>
#include <cmath>
#include <cstdio>

#include "maglev_controller.hpp"

namespace {

// Stiffness and damping per axis: N/m and N s/m for x, y, z; N m/rad and N m s/rad for the tilts.
constexpr std::array<double, 5> kp{160000.0, 160000.0, 160000.0, 25000.0, 25000.0};
constexpr std::array<double, 5> kd{3000.0, 3000.0, 3000.0, 400.0, 400.0};
// Cut-off of the velocity filter, Hz.
constexpr double velocity_filter_hz = 1000.0;

class Hover {
  public:
    int setup(const maglev_setup &s) {
        if (s.cone == nullptr) {
            std::fprintf(stderr, "hover.cpp: a controller of the cone machine, the run's is %s\n", s.machine);
            return 10;
        }
        double mass = 0.0;
        if (maglev_config_f64(s.config, "controller.nominal.rotor.mass_kg", &mass) != MAGLEV_OK) return 11;
        cone_ = s.cone;
        dt_ = s.period_s;
        alpha_ = dt_ / (dt_ + 1.0 / (2.0 * M_PI * velocity_filter_hz));
        weight_ = mass * s.gravity_m_s2;
        return MAGLEV_OK;
    }

    int step(const maglev_SensorFrame &f, maglev_ActuatorCommand &cmd) {
        std::array<double, 5> pose{}, wrench{};
        maglev_cone_pose(cone_, &f, pose.data());
        if (!primed_) {
            previous_ = pose;
            primed_ = true;
        }
        for (int i = 0; i < 5; i++) {
            velocity_[i] += alpha_ * ((pose[i] - previous_[i]) / dt_ - velocity_[i]);
            wrench[i] = -kp[i] * pose[i] - kd[i] * velocity_[i];
        }
        previous_ = pose;
        wrench[2] += weight_;
        cmd.controller_id = 3;
        return maglev_cone_currents(cone_, wrench.data(), &cmd);
    }

    void reset() {
        primed_ = false;
        velocity_ = {};
    }

  private:
    const maglev_cone *cone_ = nullptr;
    double dt_ = 0.0, alpha_ = 0.0, weight_ = 0.0;
    bool primed_ = false;
    std::array<double, 5> previous_{}, velocity_{};
};

} // namespace

int main(int argc, char **argv) {
    Hover hover;
    return maglev::serve(hover, "c++ hover", argc, argv);
}
