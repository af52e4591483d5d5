"""celltwin: logs. Sinks for a run's records (:mod:`logs.sink`), the MCAP writer
(:mod:`logs.mcap_sink`, registered as the ``mcap`` sink), its topics and schemas
(:mod:`logs.topics`), the reader, recovery and post-mortem reports. Only this package imports mcap."""

from logs import mcap_sink as _mcap_sink  # noqa: F401  (registers the "mcap" sink in logs.sink.SINKS)
