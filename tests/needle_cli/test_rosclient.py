"""needle_cli.rosclient: the pieces a command-line node needs."""

from __future__ import annotations


def test_an_action_client_made_on_a_spinning_node_has_its_lock_before_the_node_lists_it() -> None:
    # rclpy's ActionClient joins the node's waitables before it makes its lock; an executor
    # spinning the node meanwhile reads the lock at once. needle_cli's has it first.
    import rclpy
    from needle_interfaces.action import Insert

    from needle_cli.rosclient import action_client

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=0)
    try:
        node = rclpy.create_node("lock_first_probe", context=ctx, start_parameter_services=False)
        seen = []
        real_add = node.add_waitable

        def add_waitable(w):  # what a spinning executor could read at this instant
            seen.append(hasattr(w, "_lock"))
            real_add(w)

        node.add_waitable = add_waitable  # type: ignore[method-assign]
        ac = action_client(node, Insert, "/needle/insert")
        assert seen == [True]
        ac.destroy()
        node.destroy_node()
    finally:
        ctx.try_shutdown()
