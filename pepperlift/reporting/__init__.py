"""Tables and figures from the stages' JSON outputs: Table 1 and the results plot (report), the lever study's report
(ablation)."""
