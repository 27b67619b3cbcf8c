name: tab
steps:
  - kind: hold
	duration_s: 1   # ERROR-LINE: syntax
