"""HTTP clients of the tool services (vision, geometry, vlm-proxy), spread over their replicas."""

from tab_agent.clients.http import CallRecord, ServiceClient
from tab_agent.clients.replicas import Replica, ReplicaSet
from tab_agent.clients.tools import BoundToolClients, ToolClientPool

__all__ = ["BoundToolClients", "CallRecord", "Replica", "ReplicaSet", "ServiceClient", "ToolClientPool"]
