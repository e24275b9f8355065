/*
 * The figure-8 closed loop from C: the MPC a problem file describes, flown against the
 * simulated plant the same file describes, both through hexa-mpc's C interface.
 *
 *   figure8 [problem.toml]   (default problems/figure8.toml)
 *
 * Prints one line per control step to stdout (k, t, the six thrust commands, to 17
 * significant digits: the commands bit for bit) and the tracking error to stderr.
 * Build (from the repository root, after cargo build -p hexa-capi):
 *   cc -std=c99 -O2 -Icrates/hexa-capi/include examples/c/figure8.c \
 *      target/debug/libhexa_capi.a -lm -lpthread -ldl -o figure8
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "hexa_mpc.h"

static void check(HexaStatus status, const char *what) {
    if (status != HEXA_OK) {
        fprintf(stderr, "figure8: %s: %s\n", what, hexa_last_error());
        exit(1);
    }
}

int main(int argc, char **argv) {
    const char *path = argc > 1 ? argv[1] : "problems/figure8.toml";
    HexaProblem *problem = NULL;
    check(hexa_problem_load(path, &problem), "problem");
    HexaProblemInfo info;
    check(hexa_problem_info(problem, &info), "problem info");
    HexaMpc *mpc = NULL;
    check(hexa_mpc_from_problem(problem, &mpc), "mpc");
    HexaPlant *plant = NULL;
    check(hexa_plant_from_problem(problem, &plant), "plant");

    double x[12], thrusts[6], reference[12];
    double sum_sq = 0.0;
    size_t inexact = 0, fallbacks = 0;
    for (size_t k = 0; k < info.control_steps; ++k) {
        /* The loop's own clock: k / rate, not k * period. */
        double t = (double)k / info.control_rate;
        /* The real-time split: the work that needs no measurement first. */
        check(hexa_mpc_prepare(mpc, t), "prepare");
        check(hexa_plant_state(plant, x), "plant state");
        HexaStepStats stats;
        check(hexa_mpc_feedback(mpc, x, thrusts, &stats), "feedback");
        if (stats.qp_status == HEXA_QP_ALMOST_SOLVED) inexact++;
        if (stats.fallback != HEXA_FALLBACK_NONE) fallbacks++;
        printf("%zu %.17g", k, t);
        for (int i = 0; i < 6; ++i) printf(" %.17g", thrusts[i]);
        printf("\n");

        check(hexa_problem_reference(problem, t, reference, NULL), "reference");
        double e2 = 0.0;
        for (int i = 0; i < 3; ++i) e2 += (x[i] - reference[i]) * (x[i] - reference[i]);
        sum_sq += e2;

        check(hexa_plant_advance(plant, thrusts), "plant");
    }
    fprintf(stderr, "figure8 (C): %zu steps, position rms %.4f m, %zu inexact, %zu fallbacks\n",
            info.control_steps, sqrt(sum_sq / (double)info.control_steps), inexact, fallbacks);

    hexa_plant_free(plant);
    hexa_mpc_free(mpc);
    hexa_problem_free(problem);
    return 0;
}
