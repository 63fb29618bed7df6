"""The params schema: typed, validated sections of params.yaml (base, scene, learning), the whole params with lever
settings merged and checked (params), and the profiles. Schema only: it imports nothing but core.joints."""
