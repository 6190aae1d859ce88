"""The package's own exception types.

Every error a user can cause (a bad scene file, an unknown plugin, an unstable
time step, a non-finite state) is raised as one of these, with a message that
names the key, step or value and says what to do.  The CLI prints the message
without a traceback and exits non-zero.
"""


class SSPHError(Exception):
    """Base class of every error ssph raises on purpose.

    Parameters
    ----------
    message : str
        What went wrong and what to do; the CLI prints it as ``ssph: error: ...``.
    """


class SceneError(SSPHError):
    """A scene file or override is invalid (names the key and what is allowed).

    Parameters
    ----------
    message : str
        The offending key (prefixed with the scene's source), its value and the allowed ones.
    """


class PluginError(SSPHError):
    """A plugin is unknown, broken, or conflicts with another one.

    Parameters
    ----------
    message : str
        The plugin's name or origin and the problem.
    """


class StabilityError(SSPHError):
    """The time integration became non-finite or grew without bound.

    Parameters
    ----------
    message : str
        The step, time and field that failed.
    step : int, optional
        Time step at which the state became non-finite or too large.
    time : float, optional
        Simulation time of that step.
    last_state : numpy.ndarray, optional
        The last finite state, for diagnosing which term grew.
    """

    def __init__(self, message: str, step: int | None = None, time: float | None = None, last_state=None):
        super().__init__(message)
        self.step = step
        self.time = time
        self.last_state = last_state      # the last finite state, for diagnosing which term grew


class Interrupted(SSPHError):
    """A run was interrupted (Ctrl-C or SIGTERM); ``partial`` holds what was complete, if anything.

    ``states`` and ``step`` are set by the integrator: the snapshots stored
    before the interruption and the last completed step.

    Parameters
    ----------
    message : str
        What was interrupted.
    partial : Solution, optional
        The completed snapshots as a solution (saved by the CLI to ``--out``).
    states : list of numpy.ndarray, optional
        Snapshots stored before the interruption.
    step : int, optional
        The last completed time step.
    """

    def __init__(self, message: str, partial=None, states=None, step: int | None = None):
        super().__init__(message)
        self.partial = partial
        self.states = states
        self.step = step
