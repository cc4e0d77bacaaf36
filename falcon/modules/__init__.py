"""Policy-side torch modules: encoders, recurrent core, actor-critic, auxiliary heads."""
