#include <chrono>
#include <cstdio>
#include <random>
#include <gtest/gtest.h>
#include "matcher/alignment.h"
#include "util/threads.h"
TEST(ZZBench, MatchDescriptors) {
  rgm::SetThreads(2);
  std::mt19937 rng(1); std::uniform_real_distribution<float> u(0,1);
  for (int n : {3000, 8000}) {
    cv::Mat a(n,128,CV_32F), b(n,128,CV_32F);
    for (int r=0;r<n;++r){ for(int c=0;c<128;++c){a.at<float>(r,c)=u(rng);b.at<float>(r,c)=u(rng);} a.row(r)/=cv::norm(a.row(r)); b.row(r)/=cv::norm(b.row(r)); }
    for (int k=0;k<3;++k){ auto t=std::chrono::steady_clock::now(); auto m=rgm::MatchDescriptors(a,b,0.8,true,k%2==1);
      printf("n %d: %.1f ms (%zu)\n", n, std::chrono::duration<double,std::milli>(std::chrono::steady_clock::now()-t).count(), m.size()); }
  }
}
#include <torch/torch.h>
TEST(ZZBench, Parts) {
  rgm::SetThreads(2);
  torch::NoGradGuard g;
  auto a = torch::randn({8000,128}), b = torch::randn({8000,128});
  for (int k=0;k<3;++k){
    auto t=std::chrono::steady_clock::now();
    auto s = torch::mm(a.narrow(0,0,2048), b.t());
    double t1=std::chrono::duration<double,std::milli>(std::chrono::steady_clock::now()-t).count();
    auto tk = s.topk(2,1);
    double t2=std::chrono::duration<double,std::milli>(std::chrono::steady_clock::now()-t).count();
    auto mx = s.max(0);
    double t3=std::chrono::duration<double,std::milli>(std::chrono::steady_clock::now()-t).count();
    auto bt = b.t().contiguous(); auto s2 = torch::mm(a.narrow(0,0,2048), bt);
    double t4=std::chrono::duration<double,std::milli>(std::chrono::steady_clock::now()-t).count();
    auto mx2 = std::get<0>(s.max(1));
    double t5=std::chrono::duration<double,std::milli>(std::chrono::steady_clock::now()-t).count();
    printf("block 2048: mm %.1f topk %.1f max0 %.1f mm2 %.1f max1 %.1f\n", t1, t2-t1, t3-t2, t4-t3, t5-t4);
  }
}
TEST(ZZBench, Bf16) {
  rgm::SetThreads(2);
  torch::NoGradGuard g;
  auto a = torch::randn({2048,128}), b = torch::randn({8000,128});
  auto ah = a.to(torch::kBFloat16), bh = b.to(torch::kBFloat16);
  for (int k=0;k<3;++k){
    auto t=std::chrono::steady_clock::now();
    auto s = torch::mm(a, b.t());
    double t1=std::chrono::duration<double,std::milli>(std::chrono::steady_clock::now()-t).count();
    auto s2 = torch::mm(ah, bh.t());
    double t2=std::chrono::duration<double,std::milli>(std::chrono::steady_clock::now()-t).count();
    auto s3 = torch::mm(b, a.t());
    double t3=std::chrono::duration<double,std::milli>(std::chrono::steady_clock::now()-t).count();
    printf("f32 %.1f bf16 %.1f f32T %.1f\n", t1, t2-t1, t3-t2);
  }
}
