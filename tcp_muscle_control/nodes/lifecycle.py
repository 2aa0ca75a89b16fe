"""
The managed (lifecycle) behaviour every driver and controller of the hand shares.

The drivers (``dac_driver``, ``pwm_driver``, ``load_cell_driver``) and the controllers
(``<finger>/force_controller``) are ``rclpy.lifecycle`` nodes: a robot's bring-up (a lifecycle
manager, or ``ros2 lifecycle set``) configures, activates, deactivates and cleans them up
over the standard services ``<node>/change_state``, ``get_state``, ``get_available_states``,
``get_available_transitions`` and ``get_transition_graph``, and hears every transition on
``<node>/transition_event``. What each transition means for each node is on its page in
``doc/``; in brief:

* **construction**: the parameters are declared, each value checked against its range (a
  wrong one refuses the start, as before); ``/diagnostics`` reports the node's state from
  then on. Nothing is opened, nothing is driven.
* **configure**: the cross-field rules are checked, the device opened with every output in
  its safe state (0 V), the output guardian armed, the topics and services made. A failure
  (a bad parameter, a missing device) is logged with its reason, whatever was made is undone,
  and the node stays unconfigured.
* **activate**: outputs driven, samples published, control running.
* **deactivate**: every output at 0 V at once (a muscle driver), no sample published (the
  load-cell driver), no command sent (a controller, which keeps its setpoint and its
  integral); commands and setpoints received meanwhile are counted (``ignored_inactive`` on
  ``/diagnostics``) and not applied.
* **cleanup, shutdown, error**: outputs at 0 V, the device closed, the guardian disarmed only
  after the zero is written; what configure made is destroyed.

A node built with ``autostart`` (its parameter, default true) configures and activates itself
at the end of its construction, so nothing changes for anyone who does not ask for
``autostart:=false``; a configure that fails then raises its error from the constructor (the
process refuses to start, as it did). :class:`Managed` is the shared part; a node implements
``configure_node``, ``activate_node``, ``deactivate_node`` and ``cleanup_node``.
"""

import collections

from rclpy.lifecycle import TransitionCallbackReturn

from tcp_muscle_control.nodes.parameters import declare_parameters
from tcp_muscle_control.params.spec import AUTOSTART_PARAM

#: Lifecycle state labels, as ``get_state`` reports them.
UNCONFIGURED, INACTIVE, ACTIVE, FINALIZED = 'unconfigured', 'inactive', 'active', 'finalized'


def declare_autostart(node):
    """Declare ``autostart`` on ``node`` (read-only, default true) and return its value."""
    return bool(declare_parameters(node, (AUTOSTART_PARAM,),
                                   context=node.get_fully_qualified_name())[AUTOSTART_PARAM.name])


class Managed:
    """
    Mixin (before ``rclpy.lifecycle.LifecycleNode`` in the bases) of the hand's managed nodes.

    The node calls :meth:`init_managed` early in its constructor and :meth:`autostart` last.
    """

    def init_managed(self):
        """Set up the lifecycle bookkeeping (call before anything is configured)."""
        self._guard_change_state()
        #: The lifecycle state label (``unconfigured``, ``inactive``, ``active``, ...).
        self.lifecycle_state = UNCONFIGURED
        #: Why the last configure failed ('' when it did not).
        self.configure_failure = ''
        #: Commands, setpoints or samples received while not active, by input, not applied.
        self.ignored_inactive = collections.Counter()
        self._configure_error = None
        self._made = ()
        self._configured_once = False
        #: False in a composition that wired this node once and cannot wire it again.
        self.reconfigurable = True

    def _guard_change_state(self):
        """
        Answer a transition the current state does not allow with ``success: false``.

        rclpy 7.1's ``change_state`` service raises ``RCLError`` out of its callback for such a
        request (``ros2 lifecycle set`` with a transition that is not available), which would
        end the node's spin loop; the node logs it and refuses instead, as rclcpp's does.
        """
        name = f'{self.get_fully_qualified_name()}/change_state'
        for service in self.services:
            if service.service_name != name:
                continue
            inner = service.callback

            def guarded(request, response, inner=inner):
                try:
                    return inner(request, response)
                except Exception as exc:  # noqa: B902 - rclpy raises its RCLError here
                    self.get_logger().warning(
                        f'transition {request.transition.label or request.transition.id} '
                        f'refused in state {self.lifecycle_state}: '
                        f'{str(exc).split(",")[0]}')
                    response.success = False
                    return response
            service.callback = guarded

    @property
    def active(self):
        """Say whether the node is in the active state: outputs driven, samples published."""
        return self.lifecycle_state == ACTIVE

    def ignore_inactive(self, what):
        """Count an input received while not active; return True (the caller drops it)."""
        self.ignored_inactive[what] += 1
        return True

    def autostart(self, enabled):
        """Configure and activate now when ``enabled``; raise the configure error if any."""
        if not enabled:
            self.get_logger().info('autostart false: waiting unconfigured, every output at '
                                   'its safe state; configure and activate it to start')
            return
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            error = self._configure_error
            self._configure_error = None
            raise error if error is not None else RuntimeError(self.configure_failure)
        self.trigger_activate()

    # -- the entities configure made --------------------------------------------------

    def _entities(self):
        return {('publisher', e) for e in self.publishers} | {
            ('subscription', e) for e in self.subscriptions} | {
            ('timer', e) for e in self.timers} | {
            ('service', e) for e in self.services} | {('client', e) for e in self.clients}

    def _destroy_made(self):
        destroy = {'publisher': self.destroy_publisher, 'subscription':
                   self.destroy_subscription, 'timer': self.destroy_timer,
                   'service': self.destroy_service, 'client': self.destroy_client}
        for kind, entity in self._made:
            destroy[kind](entity)
        self._made = ()

    # -- transitions ------------------------------------------------------------------

    def on_configure(self, state):
        """Run ``configure_node``; on failure undo it, log the reason and stay unconfigured."""
        before = self._entities()
        try:
            if self._configured_once and not self.reconfigurable:
                raise RuntimeError(
                    'this node was wired into the composed hand at its start and cannot be '
                    'configured again in this process: restart the hand (or start it with '
                    '--autostart false, whose nodes can be cleaned up and configured again)')
            self.configure_node()
        except Exception as exc:  # noqa: B902 - every failure is the transition's, reported
            self._made = tuple(self._entities() - before)
            try:
                self.cleanup_node()
            finally:
                self._destroy_made()
            self.configure_failure = str(exc) or type(exc).__name__
            self._configure_error = exc
            self.get_logger().error(f'configure failed: {self.configure_failure}')
            return TransitionCallbackReturn.FAILURE
        self._made = tuple(self._entities() - before)
        self._configured_once = True
        self.configure_failure = ''
        self.lifecycle_state = INACTIVE
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        """Drive outputs, publish samples, run control."""
        self.activate_node()
        self.lifecycle_state = ACTIVE
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state):
        """Every output to 0 at once; inputs counted and ignored from now on."""
        self.lifecycle_state = INACTIVE
        self.deactivate_node()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state):
        """Zero the outputs, close the device, destroy what configure made."""
        self._release()
        self.lifecycle_state = UNCONFIGURED
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        """As cleanup, from any primary state; the node is finalized."""
        self._release()
        self.lifecycle_state = FINALIZED
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state):
        """Recover from a transition that raised: outputs at 0, released, unconfigured."""
        self._release()
        self.lifecycle_state = UNCONFIGURED
        return TransitionCallbackReturn.SUCCESS

    def _release(self):
        if self.lifecycle_state == ACTIVE:
            self.lifecycle_state = INACTIVE
            self.deactivate_node()
        if self._made or self.lifecycle_state == INACTIVE:
            try:
                self.cleanup_node()
            finally:
                self._destroy_made()

    def lifecycle_values(self):
        """Return the ``/diagnostics`` values of the node's lifecycle state."""
        values = {'lifecycle_state': self.lifecycle_state,
                  'ignored_inactive': str(sum(self.ignored_inactive.values()))}
        if self.configure_failure:
            values['configure_failure'] = self.configure_failure
        return values

    # -- what a node implements -------------------------------------------------------

    def configure_node(self):
        """Check the parameters, open the device in its safe state, make the interface."""

    def activate_node(self):
        """Start driving outputs, publishing samples or controlling."""

    def deactivate_node(self):
        """Every output to 0 now; stop publishing samples or commands."""

    def cleanup_node(self):
        """Zero the outputs, then release the device (and guardian); idempotent."""
