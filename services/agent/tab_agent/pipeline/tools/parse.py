"""Query Analysis (the skill's step 1): the VLM parses the query once; every later tool reads the parse.

The parse is kept in the typed state and read through `parsed_query`, never passed back by the planner.
"""

from __future__ import annotations

from tab_agent.pipeline.context import PipelineFailure
from tab_agent.pipeline.endpoints import VLM_PARSE
from tab_agent.pipeline.registry import NoArgs, ToolUsageError
from tab_agent.pipeline.run import Run
from tab_agent.pipeline.tools.frames import first_coarse_request, job_frames, start_encode_ahead
from tab_schemas.common import StrictModel
from tab_schemas.vlm import ParsedQuery, ParseQueryRequest, ParseQueryResponse


class ParseOut(StrictModel):
    parsed: ParsedQuery


async def query_parse(run: Run, _: NoArgs) -> ParseOut:
    state = run.state
    if state.options.coarse == "segment":  # the segmenter encodes the coarse filter's first frames meanwhile
        start_encode_ahead(run, first_coarse_request(state.schedule, state.schedule.coarse_probe(job_frames(state))))
    out = await run.meter.call("vlm", VLM_PARSE, ParseQueryRequest(query=state.request.query), ParseQueryResponse)
    if out.status != "ok" or out.parsed is None:
        raise PipelineFailure("query_unparseable", "the VLM's query parse could not be read", {"raw": out.raw})
    state.parsed = out.parsed
    return ParseOut(parsed=out.parsed)


def parsed_query(run: Run) -> ParsedQuery:
    if run.state.parsed is None:
        raise ToolUsageError("missing_prerequisite", "call query_parse first")
    return run.state.parsed


__all__ = ["ParseOut", "parsed_query", "query_parse"]
