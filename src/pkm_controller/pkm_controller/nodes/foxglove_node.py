"""pkm_foxglove: the live view, a Foxglove WebSocket server (foxglove-sdk) in its own process.

Forwards every machine topic (live_view.channel_table: topics.MACHINE_TOPICS, the recorder's list)
as foxglove_bridge does: a channel with message encoding "cdr" and the topic type's full `ros2msg`
definition as schema, and each message as the raw CDR bytes taken from DDS, unchanged. So the
Foxglove app's panels (Plot, Raw Messages, 3D, Diagnostics, ...) decode them as ROS messages.

Not in the control loops' way: this is a process of its own with normal scheduling (no SCHED_FIFO,
no ControlLoop). The control-rate streams are taken best effort (live_view.STREAM_VIEW_QOS), so
the loops' writers wait for no acknowledgement from the viewer. The subscriptions sit in a
callback group the executor never runs; one forwarding thread takes their samples (`take_message`,
raw) and hands the bytes to the SDK (`log`), no per-message work beyond that; the SDK's own
threads (Rust) do the WebSocket side, with a bounded queue per client (live_view.MESSAGE_BACKLOG,
the oldest dropped when a client is slow).

Services (Capability.Services): halt, resume, reset_faults, enable of the controller and reset_faults of
the plant, under their ROS names, encoding "cdr", with the `.srv` request and response definitions
as schemas; a call is deserialised, sent to the ROS service and its response serialised back (a
failure, no ROS server, a timeout, comes back as the call's error message).
Parameters (Capability.Parameters): the machine nodes' parameters, "/<node>.<name>", read-only:
read from the nodes' parameter services about once a second while a client wants them; a set
request is answered with the unchanged values and a warning status.

Parameters of this node (parameters.VIEWER): host (127.0.0.1), port (8765; 0 = any free port).
Prints `foxglove server on ws://<host>:<port>` once the server listens (the launcher reads it).
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any

import foxglove
from foxglove.websocket import Capability, ChannelView, Client, ServerListener
from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.parameter import parameter_value_to_python
from rclpy.serialization import deserialize_message, serialize_message

from pkm_controller import conversions, diagnostics, errors, live_view, parameters, topics
from pkm_controller.bag import schemas
from pkm_controller.nodes._realtime import TakenByLoop, never_called, take_each
from pkm_controller.nodes._runner import PkmNode, declare_parameters, run_node

FORWARD_IDLE_SLEEP_S = 0.005
"""Sleep of the forwarding thread when every queue was empty (s): at most 5 ms added to what a
viewer sees, ~1 % of a core when idle."""
PARAMETER_REFRESH_S = 1.0
"""Period of the parameter read-back while a client wants parameters (s)."""
PARAMETER_FIRST_READ_WAIT_S = 3.0
"""How long a client's get-parameters waits for the first read-back of every machine node that
offers its parameter services (s): without it the first answer held only the nodes read so far
(a client saw the plant's parameters and not the controller's). foxglove_bridge likewise waits
for the nodes' answers, with a timeout, before it replies."""


def _foxglove_schema(definition: schemas.MessageDefinition) -> foxglove.Schema:
    return foxglove.Schema(name=definition.type_name, encoding=live_view.SCHEMA_ENCODING,
                           data=definition.text.encode("utf-8"))


def _foxglove_parameter(name: str, value: Any) -> foxglove.Parameter:
    """A Foxglove parameter of a ROS value (floats keep their type when they are whole)."""
    if isinstance(value, float):
        return foxglove.Parameter(name, value=value, type=foxglove.ParameterType.Float64)
    if isinstance(value, list | tuple) and value and all(isinstance(v, float) for v in value):
        return foxglove.Parameter(name, value=list(value), type=foxglove.ParameterType.Float64Array)
    if isinstance(value, list | tuple):
        return foxglove.Parameter(name, value=list(value))
    return foxglove.Parameter(name, value=value)


class _Listener(ServerListener):
    """The server's callbacks (foxglove.websocket.ServerListener), run on the SDK's threads: they
    only record what clients want, or answer from what the node already holds."""

    def __init__(self, node: FoxgloveNode) -> None:
        self._node = node

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self._node.subscriptions_changed(channel.topic, +1)

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        self._node.subscriptions_changed(channel.topic, -1)

    def on_get_parameters(self, client: Client, param_names: list[str],
                          request_id: str | None = None) -> list[foxglove.Parameter]:
        return self._node.parameters_for(param_names)

    def on_set_parameters(self, client: Client, parameters: list[foxglove.Parameter],
                          request_id: str | None = None) -> list[foxglove.Parameter]:
        return self._node.refuse_parameter_change([p.name for p in parameters])

    def on_parameters_subscribe(self, param_names: list[str]) -> None:
        self._node.want_parameters(param_names, True)

    def on_parameters_unsubscribe(self, param_names: list[str]) -> None:
        self._node.want_parameters(param_names, False)


class FoxgloveNode(PkmNode):
    """Thin: the channel and service tables of live_view, served by foxglove-sdk."""

    def __init__(self) -> None:
        super().__init__(topics.VIEWER_NODE)
        declared = declare_parameters(self, parameters.VIEWER)  # fixed for the run
        self._lock = threading.Lock()
        self._subscribers: dict[str, int] = {}
        self._parameter_values: dict[str, Any] = {}
        self._parameters_read = threading.Condition(self._lock)
        self._nodes_read: set[str] = set()
        self._parameters_wanted = False
        self._parameter_subscriptions: set[str] = set()
        self.forwarded = 0
        channels, channel_problems = live_view.channel_table()
        services, service_problems = live_view.service_table()
        self.problems = channel_problems + service_problems
        for problem in self.problems:
            self.get_logger().error(problem)

        self._fg_context = foxglove.Context()
        self._take_group = TakenByLoop()
        targets: list[tuple[Any, Any]] = []
        for channel in channels:
            fg_channel = foxglove.Channel(channel.topic, schema=_foxglove_schema(channel.schema),
                                          message_encoding=live_view.MESSAGE_ENCODING,
                                          context=self._fg_context)
            subscription = self.create_subscription(
                schemas.message_class(channel.type_name), channel.topic, never_called,
                conversions.qos_profile(channel.qos), raw=True, callback_group=self._take_group)
            targets.append((subscription, fg_channel.base))
        self._targets = tuple(targets)
        self.channel_count = len(targets)

        self._service_clients: dict[str, Any] = {}
        fg_services = [self._foxglove_service(service) for service in services]
        self._parameter_clients: dict[str, tuple[Any, Any]] = {
            node: (self.create_client(ListParameters, f"/{node}/list_parameters"),
                   self.create_client(GetParameters, f"/{node}/get_parameters"))
            for node in live_view.PARAMETER_NODES}
        try:
            self.server = foxglove.start_server(
                name="pkm", host=declared["host"], port=declared["port"],
                capabilities=[Capability.Services, Capability.Parameters],
                supported_encodings=[live_view.MESSAGE_ENCODING], services=fg_services,
                server_listener=_Listener(self), context=self._fg_context,
                message_backlog_size=live_view.MESSAGE_BACKLOG)
        except Exception as error:  # the SDK raises a plain RuntimeError (port in use, bad address)
            raise errors.RosEnvironmentError(
                f"cannot serve the live view on {declared['host']}:{declared['port']}: {error}") from None
        self.address = live_view.server_address(declared["host"], self.server.port)

        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._forward_loop, name="foxglove-forward", daemon=True)
        self._thread.start()
        self.create_timer(PARAMETER_REFRESH_S, self._refresh_parameters)
        self.updater = diagnostics.Updater(self, hardware_id="pkm/foxglove")
        self.updater.add("live view", self._diag_live_view)
        self.get_logger().info(f"serving {self.channel_count} topics and {len(fg_services)} services "
                               f"on {self.address}")
        print(f"foxglove server on {self.address}", flush=True)

    # --- topics ---------------------------------------------------------------------------

    def _forward_loop(self) -> None:
        while not self._stop.is_set():
            if self._forward_once() == 0:
                time.sleep(FORWARD_IDLE_SLEEP_S)

    def _forward_once(self) -> int:
        """Take every waiting sample of every topic and hand its bytes to the server."""
        taken = 0
        for subscription, channel in self._targets:
            def forward(data: bytes, info: dict[str, Any], log: Any = channel.log) -> None:
                log(data, info.get("received_timestamp") or time.time_ns())
            try:
                taken += take_each(subscription, forward)
            except Exception as error:  # a destroyed handle at shutdown ends the forwarding
                if not self._stop.is_set():
                    self.get_logger().error(f"forwarding {subscription.topic_name} failed: {error}")
        self.forwarded += taken
        return taken

    def subscriptions_changed(self, topic: str, change: int) -> None:
        with self._lock:
            self._subscribers[topic] = max(0, self._subscribers.get(topic, 0) + change)

    # --- services -------------------------------------------------------------------------

    def _foxglove_service(self, service: live_view.ViewService) -> foxglove.Service:
        srv_type = schemas.message_class(service.type_name)
        client = self.create_client(srv_type, service.name)
        self._service_clients[service.name] = client

        def handler(request: foxglove.ServiceRequest) -> bytes:
            return self._call(service.name, srv_type, client, request.payload)

        schema = foxglove.ServiceSchema(
            service.type_name,
            request=foxglove.MessageSchema(encoding=live_view.MESSAGE_ENCODING,
                                           schema=_foxglove_schema(service.request)),
            response=foxglove.MessageSchema(encoding=live_view.MESSAGE_ENCODING,
                                            schema=_foxglove_schema(service.response)))
        return foxglove.Service(service.name, schema=schema, handler=handler)

    def _call(self, name: str, srv_type: Any, client: Any, payload: bytes) -> bytes:
        """Forward one call to the ROS service (runs on the SDK's thread; the executor thread
        completes the future). Raises with the reason, which the client gets as the failure."""
        try:
            ros_request = deserialize_message(payload, srv_type.Request)
        except Exception as error:
            raise ValueError(f"{name}: the request is not a CDR {srv_type.__name__} request: "
                             f"{error}") from None
        deadline = time.monotonic() + live_view.SERVICE_CALL_TIMEOUT_S
        while not client.service_is_ready():  # discovery can lag on a loaded host
            if time.monotonic() >= deadline:
                raise RuntimeError(f"{name}: no ROS service server (is the machine up?)")
            time.sleep(0.05)
        future = client.call_async(ros_request)
        done = threading.Event()
        future.add_done_callback(lambda _future: done.set())
        if not done.wait(max(0.0, deadline - time.monotonic())):
            client.remove_pending_request(future)
            raise TimeoutError(f"{name}: no answer within {live_view.SERVICE_CALL_TIMEOUT_S:g} s")
        response = future.result()
        if response is None:
            raise RuntimeError(f"{name}: the call failed: {future.exception()}")
        data: bytes = serialize_message(response)
        return data

    # --- parameters -----------------------------------------------------------------------

    def parameters_for(self, names: list[str]) -> list[foxglove.Parameter]:
        """The parameters asked for (all when names is empty), from the last read-back; the first
        time, after waiting up to PARAMETER_FIRST_READ_WAIT_S for every offering node's read-back."""
        offering = {node for node, (list_client, get_client) in self._parameter_clients.items()
                    if list_client.service_is_ready() and get_client.service_is_ready()}
        with self._lock:
            self._parameters_wanted = True
            self._parameters_read.wait_for(lambda: offering <= self._nodes_read, PARAMETER_FIRST_READ_WAIT_S)
            values = dict(self._parameter_values)
        chosen = names or sorted(values)
        return [_foxglove_parameter(name, values[name]) for name in chosen if name in values]

    def refuse_parameter_change(self, names: list[str]) -> list[foxglove.Parameter]:
        self.server.publish_status(
            "pkm live view: parameters are read-only here; set them with `ros2 param set` "
            f"(refused: {', '.join(names)})", foxglove.StatusLevel.Warning)
        return self.parameters_for(names) if names else []

    def want_parameters(self, names: list[str], subscribe: bool) -> None:
        with self._lock:
            self._parameters_wanted = True
            if subscribe:
                self._parameter_subscriptions.update(names)
            else:
                self._parameter_subscriptions.difference_update(names)

    def _refresh_parameters(self) -> None:
        """Executor thread: ask every machine node for its parameters (asynchronously)."""
        with self._lock:
            if not self._parameters_wanted:
                return
        for node, (list_client, get_client) in self._parameter_clients.items():
            if not list_client.service_is_ready() or not get_client.service_is_ready():
                continue
            request = ListParameters.Request()
            future = list_client.call_async(request)
            future.add_done_callback(
                lambda f, node=node, get_client=get_client: self._on_listed(node, get_client, f))

    def _on_listed(self, node: str, get_client: Any, future: Any) -> None:
        result = future.result()
        if result is None:
            return
        names = list(result.result.names)
        request = GetParameters.Request()
        request.names = names
        get_future = get_client.call_async(request)
        get_future.add_done_callback(lambda f: self._on_values(node, names, f))

    def _on_values(self, node: str, names: list[str], future: Any) -> None:
        result = future.result()
        if result is None:
            return
        values = {live_view.parameter_name(node, name): parameter_value_to_python(value)
                  for name, value in zip(names, result.values, strict=False)}
        with self._lock:
            changed = {k: v for k, v in values.items() if self._parameter_values.get(k) != v}
            self._parameter_values.update(values)
            self._nodes_read.add(node)
            self._parameters_read.notify_all()
            published = [k for k in changed if k in self._parameter_subscriptions]
        if published:
            self.server.publish_parameter_values([_foxglove_parameter(k, changed[k]) for k in published])

    # --- diagnostics and shutdown ---------------------------------------------------------

    def _diag_live_view(self, status: diagnostics.StatusBuilder) -> None:
        with self._lock:
            watched = sorted(topic for topic, count in self._subscribers.items() if count > 0)
        if self.problems:
            status.summary(diagnostics.WARN, f"{len(self.problems)} topic(s)/service(s) not offered: "
                                             f"{self.problems[0]}")
        else:
            status.summary(diagnostics.OK, f"serving on {self.address}")
        status.add("address", self.address)
        status.add("channels [-]", self.channel_count)
        status.add("subscribed channels [-]", len(watched))
        status.add("messages forwarded [-]", self.forwarded)

    def close(self) -> None:
        """Stop forwarding and the server (idempotent)."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.server.stop()


def main(args: list[str] | None = None) -> None:
    try:
        run_node(FoxgloveNode, args)
    except errors.ConfigError as error:
        print(f"{topics.VIEWER_NODE}: configuration error: {error}", file=sys.stderr)
        sys.exit(3)
    except errors.RosEnvironmentError as error:
        print(f"{topics.VIEWER_NODE}: {error}", file=sys.stderr)
        sys.exit(4)


if __name__ == "__main__":
    main()
