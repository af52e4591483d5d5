"""celltwin: logs. Sinks for a run's records (:mod:`logs.sink`); only this package imports mcap."""
