#include "regulator.h"

#include <math.h>

void regulator_init(regulator *r, const regulator_params *p) {
    r->p = *p;
    r->setpoint_kpa = r->target_kpa = r->out_kpa = r->t_s = 0.0;
    r->direction = 1.0;
    r->forced_kpa = -1.0;
    r->forced_at_s = 0.0;
    r->stuck_at_s = r->no_supply_at_s = -1.0;
}

void regulator_advance(regulator *r, double t_s) {
    double dt = t_s - r->t_s;
    if (dt <= 0.0) return;
    r->t_s = t_s;
    if (r->forced_kpa >= 0.0 && t_s >= r->forced_at_s) {
        r->out_kpa = r->forced_kpa;
        return;
    }
    if (r->stuck_at_s >= 0.0 && t_s >= r->stuck_at_s) return;
    double target = (r->no_supply_at_s >= 0.0 && t_s >= r->no_supply_at_s) ? 0.0 : r->target_kpa;
    r->out_kpa += (target - r->out_kpa) * (1.0 - exp(-dt / r->p.tau_s));
}

void regulator_command_volts(regulator *r, double volts, double t_s) {
    regulator_advance(r, t_s);
    double sp = volts / r->p.input_v * r->p.max_kpa;
    if (sp < 0.0) sp = 0.0;
    if (sp == r->setpoint_kpa) return;
    r->direction = sp > r->setpoint_kpa ? 1.0 : -1.0;
    r->setpoint_kpa = sp;
    if (sp < r->p.min_kpa || sp <= 0.0) {
        r->target_kpa = 0.0; /* below its minimum the regulator vents */
        return;
    }
    double eff = sp - r->direction * r->p.hysteresis_kpa / 2.0;
    if (eff < 0.0) eff = 0.0;
    if (fabs(eff - r->target_kpa) > r->p.dead_band_kpa) r->target_kpa = eff;
}

double regulator_monitor_volts(regulator *r, double t_s, double noise) {
    regulator_advance(r, t_s);
    return 1.0 + 4.0 * (r->out_kpa + noise * r->p.noise_kpa) / r->p.max_kpa;
}
