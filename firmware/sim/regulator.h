/* A simulated SMC ITV00x0 regulator: first-order response, dead band, hysteresis, vents
 * below its minimum set pressure; the monitor output is 1-5 V for 0-100 % F.S. Same model
 * and parameters as armctl/sim/regulators.py (the harness gets them from the rig file). */
#ifndef ARMCTL_SIM_REGULATOR_H
#define ARMCTL_SIM_REGULATOR_H

typedef struct {
    double max_kpa, min_kpa, tau_s, dead_band_kpa, hysteresis_kpa, noise_kpa, input_v;
} regulator_params;

typedef struct {
    regulator_params p;
    double setpoint_kpa, target_kpa, out_kpa, direction, t_s;
    double forced_kpa; /* < 0: none; else the output is held there (failed open) */
    double forced_at_s;
    double stuck_at_s;     /* from then on the output is frozen (< 0: never) */
    double no_supply_at_s; /* from then on the output decays to 0 (< 0: never) */
} regulator;

void regulator_init(regulator *r, const regulator_params *p);
void regulator_advance(regulator *r, double t_s);
void regulator_command_volts(regulator *r, double volts, double t_s);
double regulator_monitor_volts(regulator *r, double t_s, double noise_sigma_kpa_draw);

#endif
