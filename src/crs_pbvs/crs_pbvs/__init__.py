"""PBVS control law, controller node, bag recording and replay, scenario runner, plots and CLI."""
