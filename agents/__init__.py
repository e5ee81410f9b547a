"""Robot agents: pure motion and right-of-way logic, and the robot process around them."""
