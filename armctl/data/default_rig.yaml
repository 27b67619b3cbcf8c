# The paper's rig: six SMC ITV0030-2BL regulators (1-500 kPa, 0-5 V input, 1-5 V monitor)
# behind a microcontroller board with a 12-bit DAC per channel (MCP4728-style) and a 12-bit
# ADC on every monitor output. Chamber order is segment-major: s1c1, s1c2, s1c3, s2c1, ...
# Every field is documented in docs/hardware.md.
name: paper-rig-6x-itv0030
# The slew limit (kPa/s) of every protocol that sets no limits.max_slew_kpa_s. The ITV0030
# answers a step within about 0.1 s: at 100 kPa/s a command moves at most 10 kPa in that
# time, so the measured pressure keeps up and a soft chamber is never shock-inflated. The
# shipped protocols move at 50-100 kPa/s.
default_max_slew_kpa_s: 100
defaults:
  part: ITV0030-2BL
  model: ITV0030
  input_signal: 0-5V
  dac_bits: 12
  monitor:
    present: true
    v_min: 1.0
    v_max: 5.0
    adc_bits: 12
    adc_vref_v: 5.5
channels:
  - {name: s1c1}
  - {name: s1c2}
  - {name: s1c3}
  - {name: s2c1}
  - {name: s2c2}
  - {name: s2c3}
board:
  baud: 115200
  watchdog_ms: 500
  banner_timeout_s: 3.0
  reply_timeout_s: 0.02
  retries: 3
sim:
  tau_s: 0.15
  dead_band_fs: 0.002
  hysteresis_fs: 0.005
  noise_kpa: 0.2
  fault_time_s: 1.0
