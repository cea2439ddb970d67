"""Diagnostic aggregator node (pkm_diagnostic_aggregator), as ROS 2's diagnostic_aggregator.

Subscribes to /diagnostics, feeds every status to diagnostic_analyzers.Aggregator (the analyzers
of config/aggregator.yaml, diagnostic_aggregator's format), and publishes at its pub_rate (1 Hz)
/diagnostics_agg (DiagnosticArray: the items under their full paths, /PKM/Controller/control
loop, plus each analyzer's own item, /PKM/Controller) and /diagnostics_toplevel_state
(DiagnosticStatus "toplevel_state": the worst level). Items whose source falls silent for
longer than their analyzer's timeout go STALE. QoS as diagnostic_aggregator: the subscription
reliable with a history of history_depth (1000), the publishers keep last 1, reliable.

Parameter: config_file (the analyzers' YAML; "" = config/aggregator.yaml). The node's own status
("pkm_diagnostic_aggregator: aggregation", on /diagnostics) says how many items it aggregates,
which statuses no analyzer matched and which analyzers could not be loaded.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from pkm_controller import conversions, diagnostic_analyzers, diagnostics, errors, parameters, topics
from pkm_controller.nodes._runner import PkmNode, declare_parameters, run_node

DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "config" / "aggregator.yaml"


def load_analyzers(path: str | Path) -> dict[str, Any]:
    """The mapping under `analyzers: ros__parameters:` of a diagnostic_aggregator YAML file;
    ConfigError naming the file and the problem otherwise."""
    try:
        text = Path(path).read_text()
    except OSError as error:
        raise errors.ConfigError(f"{path}: cannot read the analyzers file: {error.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise errors.ConfigError(f"{path}: not valid YAML: {error}") from None
    section = data.get("analyzers") if isinstance(data, dict) else None
    parameters = section.get("ros__parameters") if isinstance(section, dict) else None
    if not isinstance(parameters, dict):
        raise errors.ConfigError(f"{path}: expected diagnostic_aggregator's layout "
                                 "'analyzers: ros__parameters: {path: ..., <analyzer>: {type: ..., ...}}'")
    return parameters


def to_status(msg: Any) -> diagnostic_analyzers.Status:
    return diagnostic_analyzers.Status(msg.name, conversions.diagnostic_level(msg.level), msg.message,
                                       msg.hardware_id, tuple((kv.key, kv.value) for kv in msg.values))


def to_msg(status: diagnostic_analyzers.Status) -> Any:
    msg = DiagnosticStatus()
    msg.level = bytes([status.level])
    msg.name = status.name
    msg.message = status.message
    msg.hardware_id = status.hardware_id
    msg.values = [KeyValue(key=k, value=v) for k, v in status.values]
    return msg


class AggregatorNode(PkmNode):
    """Thin: subscribe, feed the pure aggregator, publish."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(topics.AGGREGATOR_NODE, **kwargs)
        config_file = declare_parameters(self, parameters.AGGREGATOR)["config_file"] or str(DEFAULT_CONFIG)
        self.config_file = config_file
        try:
            self.aggregator = diagnostic_analyzers.Aggregator(load_analyzers(config_file), time.monotonic())
        except diagnostic_analyzers.AnalyzerConfigError as error:
            raise errors.ConfigError(f"{config_file}: {error}") from None
        for problem in self.aggregator.problems:
            self.get_logger().error(f"{config_file}: {problem}")
        settings = self.aggregator.config
        self.received = 0
        self.last_report: diagnostic_analyzers.Report | None = None
        self.agg_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS_AGG.name,
                                             conversions.qos_profile(topics.DIAGNOSTICS_AGG.qos))
        self.toplevel_pub = self.create_publisher(DiagnosticStatus, topics.DIAGNOSTICS_TOPLEVEL.name,
                                                  conversions.qos_profile(topics.DIAGNOSTICS_TOPLEVEL.qos))
        # diagnostic_aggregator: system-default (reliable) QoS with keep last history_depth.
        subscription = topics.QosSpec(True, settings.history_depth, False, "diagnostic_aggregator's input")
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, self._on_diagnostics,
                                 conversions.qos_profile(subscription))
        self.updater = diagnostics.Updater(self, hardware_id="pkm/diagnostics")
        self.updater.add("aggregation", self._diag_aggregation)
        self.create_timer(1.0 / settings.pub_rate_hz, self._publish)
        self.get_logger().info(f"analyzers from {config_file}: base path '{settings.base_path or '/'}', "
                               f"{settings.pub_rate_hz:g} Hz")

    def _on_diagnostics(self, msg: Any) -> None:
        self.received += 1
        critical = self.aggregator.add((to_status(s) for s in msg.status), time.monotonic())
        if critical is not None:
            self.toplevel_pub.publish(to_msg(critical))

    def _publish(self) -> None:
        report = self.aggregator.report(time.monotonic())
        self.last_report = report
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [to_msg(s) for s in report.statuses]
        self.agg_pub.publish(array)
        self.toplevel_pub.publish(to_msg(report.toplevel))

    def _diag_aggregation(self, status: diagnostics.StatusBuilder) -> None:
        report = self.last_report
        problems = self.aggregator.problems
        if problems:
            status.summary(diagnostics.ERROR, f"{len(problems)} analyzer(s) not loaded: {problems[0]}; "
                                              f"fix {self.config_file}")
        elif report is not None and report.other_names:
            status.summary(diagnostics.WARN, f"{len(report.other_names)} status(es) matched by no analyzer, "
                                             f"shown under Other: {', '.join(report.other_names[:3])}; add "
                                             f"an analyzer for them to {self.config_file}")
        else:
            status.summary(diagnostics.OK, "aggregating")
        status.add("config file", self.config_file)
        status.add("arrays received [-]", self.received)
        if report is not None:
            status.add("items published [-]", len(report.statuses))
            status.add("top-level level [-]", diagnostic_analyzers.LEVEL_MESSAGES[report.toplevel.level])


def main(args: list[str] | None = None) -> None:
    try:
        run_node(AggregatorNode, args)
    except errors.ConfigError as error:
        print(f"pkm_diagnostic_aggregator: configuration error: {error}", file=sys.stderr)
        sys.exit(3)


if __name__ == "__main__":
    main()
