"""Ground-truth scoring of grasps and fills: the only reader of the simulator's true poses.

Imported only by the code that scores runs and campaigns, never by perception or control (an import-linter
contract in pyproject.toml enforces it).
"""
