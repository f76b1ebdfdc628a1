"""umarm bench: the emulated arm's bus timing model, fault injection, scenarios and orchestration.

Nothing here is imported by ``host/``: the host never knows whether it talks to the bench.
"""
