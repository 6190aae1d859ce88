"""The package's own exception types.

Every error a user can cause (a bad scene file, an unknown plugin, an unstable
time step, a non-finite state) is raised as one of these, with a message that
names the key, step or value and says what to do.  The CLI prints the message
without a traceback and exits non-zero.
"""


class SSPHError(Exception):
    """Base class of every error ssph raises on purpose."""


class SceneError(SSPHError):
    """A scene file or override is invalid (names the key and what is allowed)."""


class PluginError(SSPHError):
    """A plugin is unknown, broken, or conflicts with another one."""


class StabilityError(SSPHError):
    """The time integration became non-finite or grew without bound."""

    def __init__(self, message: str, step: int | None = None, time: float | None = None, last_state=None):
        super().__init__(message)
        self.step = step
        self.time = time
        self.last_state = last_state      # the last finite state, for diagnosing which term grew


class Interrupted(SSPHError):
    """A run was interrupted (Ctrl-C or SIGTERM); ``partial`` holds what was complete, if anything.

    ``states`` and ``step`` are set by the integrator: the snapshots stored
    before the interruption and the last completed step.
    """

    def __init__(self, message: str, partial=None, states=None, step: int | None = None):
        super().__init__(message)
        self.partial = partial
        self.states = states
        self.step = step
