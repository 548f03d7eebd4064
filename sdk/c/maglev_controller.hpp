// maglev-rt C ABI runner for C++17: a controller is a class.
//
//     struct Hover {
//         int setup(const maglev_setup &s);                                       // optional
//         int step(const maglev_SensorFrame &f, maglev_ActuatorCommand &c);         // required
//         void reset();                                                           // optional
//         bool align(const maglev_ActuatorCommand &applied);                      // optional
//     };
//     int main(int argc, char **argv) { Hover h; return maglev::serve(h, "c++ hover", argc, argv); }
//
// maglev::serve hands the object to maglev_serve (maglev_controller.h) through
// callbacks that call its methods; the methods it lacks are left NULL. An
// exception that leaves a callback ends the run as an error code would
// (MAGLEV_ERR_CXX_EXCEPTION): it never unwinds into the library. The same for
// the MB motor: maglev::serve_mb, with its wire types.
#ifndef MAGLEV_CONTROLLER_HPP
#define MAGLEV_CONTROLLER_HPP

#include <type_traits>
#include <utility>

#include "maglev_controller.h"

/* The code a callback returns when the method threw. */
#define MAGLEV_ERR_CXX_EXCEPTION 99

namespace maglev {
namespace detail {

template <class, class = void> struct has_setup : std::false_type {};
template <class T>
struct has_setup<T, std::void_t<decltype(std::declval<T &>().setup(std::declval<const maglev_setup &>()))>>
    : std::true_type {};
template <class, class = void> struct has_reset : std::false_type {};
template <class T>
struct has_reset<T, std::void_t<decltype(std::declval<T &>().reset())>> : std::true_type {};
template <class, class, class = void> struct has_align : std::false_type {};
template <class T, class C>
struct has_align<T, C, std::void_t<decltype(std::declval<T &>().align(std::declval<const C &>()))>>
    : std::true_type {};

template <class T> int setup(void *user, const maglev_setup *s) noexcept {
    try {
        return static_cast<T *>(user)->setup(*s);
    } catch (...) {
        return MAGLEV_ERR_CXX_EXCEPTION;
    }
}
template <class T, class F, class C> int step(void *user, const F *frame, C *command) noexcept {
    try {
        return static_cast<T *>(user)->step(*frame, *command);
    } catch (...) {
        return MAGLEV_ERR_CXX_EXCEPTION;
    }
}
template <class T> void reset(void *user) noexcept {
    try {
        static_cast<T *>(user)->reset();
    } catch (...) {
    }
}
template <class T, class C> int align(void *user, const C *applied) noexcept {
    try {
        return static_cast<T *>(user)->align(*applied) ? 1 : 0;
    } catch (...) {
        return 0;
    }
}

/* The callbacks of T for a controller struct `R` (frame F, command C). */
template <class R, class F, class C, class T> R callbacks(T &controller, const char *name) {
    R r{};
    r.contract_version = MAGLEV_CONTRACT_VERSION;
    r.name = name;
    r.user = &controller;
    if constexpr (has_setup<T>::value) r.setup = &setup<T>;
    r.step = &step<T, F, C>;
    if constexpr (has_reset<T>::value) r.reset = &reset<T>;
    if constexpr (has_align<T, C>::value) r.align = &align<T, C>;
    return r;
}

} // namespace detail

/* Serves `controller` (a controller of the cone machine); the exit status. */
template <class T> int serve(T &controller, const char *name, int argc, char **argv) {
    auto c = detail::callbacks<maglev_controller, maglev_SensorFrame, maglev_ActuatorCommand>(controller, name);
    return maglev_serve(&c, argc, argv);
}

/* Serves `controller` (a controller of the MB motor); the exit status. */
template <class T> int serve_mb(T &controller, const char *name, int argc, char **argv) {
    auto c = detail::callbacks<maglev_mb_controller, maglev_MbSensorFrame, maglev_MbDamperCommand>(controller, name);
    return maglev_serve_mb(&c, argc, argv);
}

} // namespace maglev

#endif // MAGLEV_CONTROLLER_HPP
