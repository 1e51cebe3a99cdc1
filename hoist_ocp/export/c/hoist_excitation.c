/* hoist_excitation.c - the head-sheave excitation of hoist_ocp.excitation, its parameters given at
 * run time (hoist_excitation in hoist.h). Hand-written; part of hoist.c.
 *   fixed:  e = amp sin(omega t)
 *   sheave: e = amp sin(psi), psi = 2 (l - l0) / D + phase (the rope paid out over a sheave of
 *           diameter D), so ed = amp cos(psi) 2 v / D, edd = amp (cos(psi) 2 a / D - sin(psi) (2 v / D)^2):
 *           frequency |v| / (pi D), none at rest. */
#include <math.h>
#include "hoist.h"

int hoist_excitation_eval(const hoist_excitation *exc, double t, double *drive) {
    if (exc->kind == HOIST_EXCITATION_FIXED) {
        drive[3] = exc->amp * exc->omega * cos(exc->omega * t);
        drive[4] = -exc->amp * exc->omega * exc->omega * sin(exc->omega * t);
        return 0;
    }
    if (exc->kind == HOIST_EXCITATION_SHEAVE && exc->diameter > 0.0) {
        double psi = 2.0 * (drive[0] - exc->l0) / exc->diameter + exc->phase;
        double rate = 2.0 * drive[1] / exc->diameter, s = sin(psi), c = cos(psi);
        drive[3] = exc->amp * c * rate;
        drive[4] = exc->amp * (c * (2.0 * drive[2] / exc->diameter) - s * rate * rate);
        return 0;
    }
    return 1;
}

double hoist_excitation_displacement(const hoist_excitation *exc, double t, const double *drive) {
    if (exc->kind == HOIST_EXCITATION_FIXED) return exc->amp * sin(exc->omega * t);
    if (exc->kind == HOIST_EXCITATION_SHEAVE && exc->diameter > 0.0)
        return exc->amp * sin(2.0 * (drive[0] - exc->l0) / exc->diameter + exc->phase);
    return 0.0;
}
