# Perception: the camera networks (face detection and embedding, pose, body
# embedding) on OpenCV DNN, the per-frame pipeline and its worker thread.
# docs/perception.md. The only module that links OpenCV.
tether_library(NAME tether_perception
  SRCS types.cc assets.cc image_util.cc model_loading.cc face_detector.cc face_embedder.cc
       body_embedder.cc openpose_decoder.cc pose_estimator.cc pipeline.cc worker.cc
       perception_bench.cc
  PUBLIC_DEPS tether_config tether_measurements tether_models
              opencv_core opencv_imgproc opencv_dnn
              absl::status absl::statusor absl::strings absl::synchronization absl::time
              Threads::Threads
  DEPS opencv_imgcodecs opencv_objdetect)
target_include_directories(tether_perception SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})

# Models fetched by scripts/fetch-models (npm) live here unless
# TETHER_MODELS_DIR says otherwise; the shared assets come from
# TETHER_ASSETS_DIR (TETHER_DEFAULT_ASSETS_DIR).
set(TETHER_DEFAULT_MODELS_DIR "${PROJECT_SOURCE_DIR}/models"
    CACHE PATH "Default location of the fetched perception models")
target_compile_definitions(tether_perception PRIVATE
    TETHER_DEFAULT_ASSETS_DIR="${TETHER_DEFAULT_ASSETS_DIR}"
    TETHER_DEFAULT_MODELS_DIR="${TETHER_DEFAULT_MODELS_DIR}")

tether_test(NAME perception_decoder_test
  SRCS openpose_decoder_test.cc face_decoders_test.cc image_util_test.cc
  DEPS tether_perception)
tether_test(NAME perception_model_test
  SRCS face_detector_test.cc face_embedder_test.cc body_embedder_test.cc pose_estimator_test.cc
       model_loading_test.cc
  DEPS tether_perception opencv_imgcodecs)
tether_test(NAME perception_pipeline_test
  SRCS pipeline_test.cc worker_test.cc
  DEPS tether_perception opencv_imgcodecs)
foreach(t perception_decoder_test perception_model_test perception_pipeline_test)
  target_compile_definitions(${t} PRIVATE TETHER_DEFAULT_MODELS_DIR="${TETHER_DEFAULT_MODELS_DIR}")
endforeach()
