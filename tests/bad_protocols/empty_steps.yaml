name: empty-steps
steps: []   # ERROR-LINE: at least 1
