name: no-steps   # ERROR-LINE: missing required field 'steps'
rate_hz: 100
