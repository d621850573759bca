"""mpil inside LeRobot's own tools: the deep ProDMP as a LeRobot policy (`--policy.type=prodmp`) and mpil's tasks
as LeRobot environments (`--env.type=mpil_box_push`, `mpil_pick`).

LeRobot imports this package when told to discover it, so that no second distribution is needed:

    lerobot-train --policy.discover_packages_path=mpil.lerobot --policy.type=prodmp ...
    lerobot-eval --env.discover_packages_path=mpil.lerobot --env.type=mpil_box_push --policy.path=...

Importing it registers the policy and the environments with LeRobot's registries.
"""

from mpil.lerobot import configuration_prodmp, envs  # noqa: E402,F401  (registers the policy and the envs)
