"""Low-level control: actions, the planner z(x, a), and the controllers behind one interface."""
