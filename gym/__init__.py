"""The Gymnasium interface (gymnasium is the optional extra `gym`): importing this package
registers PileRetrieval-v0 (env.py), so that

    import pile_retrieval.gym
    env = gymnasium.make("PileRetrieval-v0", scenarios=[...], max_actions=5)

or, without the import, gymnasium.make("pile_retrieval.gym:PileRetrieval-v0", ...)."""

ENV_ID = "PileRetrieval-v0"
ENTRY_POINT = "pile_retrieval.gym.env:PileRetrievalEnv"


def register() -> None:
    """Registers PileRetrieval-v0 with gymnasium (once)."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point=ENTRY_POINT)


try:
    import gymnasium  # noqa: F401 - registered only where the extra is installed
except ModuleNotFoundError:
    pass
else:
    register()
