"""What every node's main shares (nodes/common.py): the shutdown that a signal can race."""
import pytest
import rclpy

from peltier_chamber.nodes.common import RCLError, shut_down


class SignalAfterOk:
    """An rcl context that a Ctrl-C shuts down right after its first ``ok()`` answered True:
    what rclpy's signal thread does when it lands inside ``try_shutdown``."""

    def __init__(self, inner):
        self.inner = inner
        self.raced = False

    def __enter__(self):
        return self.inner.__enter__()

    def __exit__(self, *exc):
        return self.inner.__exit__(*exc)

    def ok(self):
        was = self.inner.ok()
        if was and not self.raced:
            self.raced = True
            self.inner.shutdown()
        return was

    def __getattr__(self, name):
        return getattr(self.inner, name)


def raced_context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=0)
    inner = ctx._Context__context
    ctx._Context__context = SignalAfterOk(inner)
    return ctx, inner


def test_a_signal_between_ok_and_shutdown_is_no_traceback():
    ctx, inner = raced_context()
    with pytest.raises(RCLError, match='rcl_shutdown already called'):
        rclpy.try_shutdown(context=ctx)          # what a node's exit printed (CI, 24 Dec)
    ctx, inner = raced_context()
    shut_down(ctx)
    assert not inner.ok() and not ctx.ok()


def test_a_context_still_up_after_a_refused_shutdown_is_raised():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=0)
    inner = ctx._Context__context

    class Refuses(SignalAfterOk):
        def ok(self):
            return self.inner.ok()

        def shutdown(self):
            raise RCLError('refused for another reason')

    ctx._Context__context = Refuses(inner)
    with pytest.raises(RCLError, match='another reason'):
        shut_down(ctx)
    inner.shutdown()
