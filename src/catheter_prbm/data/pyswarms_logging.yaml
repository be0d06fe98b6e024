# Handed to pyswarms through LOG_CFG while it is imported and while optimisers are built, in place
# of its default, which adds console and report.log handlers to the root logger. Incremental:
# it only sets the level of pyswarms' own loggers and touches nothing else.
version: 1
incremental: true
loggers:
  pyswarms:
    level: WARNING
