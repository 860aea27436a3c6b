"""A miniature stage-0 recipe (seconds to build) for tests that need artifacts of the real layout."""

MINI = dict(clips=16, llm_steps=3, visual_tokens=4, clip_steps=3, backbone_steps=2, clip_batch=16, llm_batch=8,
            backbone_batch=8, vocab_size=400,
            llm=dict(hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2,
                     num_key_value_heads=2, max_position_embeddings=256, tie_word_embeddings=True),
            clip_vision=dict(hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=2,
                             image_size=64, patch_size=16),
            clip_text=dict(hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2,
                           max_position_embeddings=32),
            resnet50=dict(embedding_size=8, hidden_sizes=[8, 16, 32, 64], depths=[1, 1, 1, 1],
                          layer_type="bottleneck"),
            vit_b=dict(hidden_size=32, num_hidden_layers=1, num_attention_heads=2, intermediate_size=64,
                       image_size=64, patch_size=16))
