"""The server process: runtime (ingestion, loop thread, API, console, operator, state out started
and stopped together), the control API, headless runs, real-time scheduling and the standing job.
Import the modules themselves (`server.app.runtime`, ...): this package re-exports nothing, so
that the recorder and console can use `server.app.scheduling` without loading the runtime."""
