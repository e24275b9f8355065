// The figure-8 closed loop from C++: the same loop as figure8.c, with the handles owned by
// std::unique_ptr and a failed call thrown as an exception naming what failed.
//
//   figure8_cpp [problem.toml]   (default problems/figure8.toml)
//
// Prints the same lines as figure8.c. Build (from the repository root):
//   c++ -std=c++17 -O2 -Icrates/hexa-capi/include examples/c/figure8.cpp
//       target/debug/libhexa_capi.a -lpthread -ldl -lm -o figure8_cpp
#include <array>
#include <cmath>
#include <cstdio>
#include <memory>
#include <stdexcept>
#include <string>

#include "hexa_mpc.h"

namespace hexa {

// A failed call, with the library's message.
struct Error : std::runtime_error {
    Error(const std::string &what, HexaStatus status)
        : std::runtime_error(what + ": " + hexa_last_error()), status(status) {}
    HexaStatus status;
};

inline void check(HexaStatus status, const char *what) {
    if (status != HEXA_OK) throw Error(what, status);
}

template <typename T, void (*Free)(T *)>
struct Deleter {
    void operator()(T *p) const { Free(p); }
};
template <typename T, void (*Free)(T *)>
using Handle = std::unique_ptr<T, Deleter<T, Free>>;

using Problem = Handle<HexaProblem, hexa_problem_free>;
using Mpc = Handle<HexaMpc, hexa_mpc_free>;
using Plant = Handle<HexaPlant, hexa_plant_free>;

using State = std::array<double, 12>;
using Thrusts = std::array<double, 6>;

template <typename H, typename Make>
H make(Make make_it, const char *what) {
    typename H::pointer raw = nullptr;
    check(make_it(&raw), what);
    return H(raw);
}

}  // namespace hexa

int main(int argc, char **argv) try {
    const char *path = argc > 1 ? argv[1] : "problems/figure8.toml";
    auto problem = hexa::make<hexa::Problem>(
        [&](HexaProblem **out) { return hexa_problem_load(path, out); }, "problem");
    HexaProblemInfo info{};
    hexa::check(hexa_problem_info(problem.get(), &info), "problem info");
    auto mpc = hexa::make<hexa::Mpc>(
        [&](HexaMpc **out) { return hexa_mpc_from_problem(problem.get(), out); }, "mpc");
    auto plant = hexa::make<hexa::Plant>(
        [&](HexaPlant **out) { return hexa_plant_from_problem(problem.get(), out); }, "plant");

    hexa::State x{}, reference{};
    hexa::Thrusts thrusts{};
    double sum_sq = 0.0;
    for (std::size_t k = 0; k < info.control_steps; ++k) {
        const double t = static_cast<double>(k) / info.control_rate;
        hexa::check(hexa_mpc_prepare(mpc.get(), t), "prepare");
        hexa::check(hexa_plant_state(plant.get(), x.data()), "plant state");
        HexaStepStats stats{};
        hexa::check(hexa_mpc_feedback(mpc.get(), x.data(), thrusts.data(), &stats), "feedback");
        std::printf("%zu %.17g", k, t);
        for (double u : thrusts) std::printf(" %.17g", u);
        std::printf("\n");
        hexa::check(hexa_problem_reference(problem.get(), t, reference.data(), nullptr),
                    "reference");
        for (int i = 0; i < 3; ++i) sum_sq += (x[i] - reference[i]) * (x[i] - reference[i]);
        hexa::check(hexa_plant_advance(plant.get(), thrusts.data()), "plant");
    }
    std::fprintf(stderr, "figure8 (C++): %zu steps, position rms %.4f m\n", info.control_steps,
                 std::sqrt(sum_sq / static_cast<double>(info.control_steps)));
    return 0;
} catch (const hexa::Error &e) {
    std::fprintf(stderr, "figure8_cpp: %s\n", e.what());
    return 1;
}
