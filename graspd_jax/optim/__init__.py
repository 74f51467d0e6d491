"""The batched optimiser: our Adam (`adam`), the initial poses (`init_poses`) and
`optimizer` (`optimize`, and the compiled `init_state` / `run_chunk` it is made of)."""
